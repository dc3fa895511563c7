//! The tiled solve of a very large network (Locate3D's semi-distributed scheme, offline): the
//! largest component is cut into compact tiles of about `[large] tile_nodes` nodes, each tile
//! (with a halo of `tile_halo_hops` hops around it) is solved on its own by the large-network
//! path, on every core at once, and the tiles are stitched into one map by the motions (yaw
//! and translation: the IMU levels every tile alike) that best agree on the nodes they share
//! and on the hard anchors. Every stage costs the same per node whatever the network's size,
//! so time and memory grow linearly with the nodes, where one factorisation of the whole
//! network grows faster. The price is accuracy: each tile knows only its own measurements,
//! and its map is worst at its edges (100k city: 0.81–0.93 m median against 0.54 m whole).
//!
//! 1. **Tiles**: a grid over a rough map of the component ([`rough_map`]: landmark MDS of hop
//!    counts), strips of equal counts across its longer axis, each cut into cells of equal
//!    counts, as many each way as keeps them near-square. (A recursive bisection by hop
//!    distance, tried first, cut wedges that met at the centre, and their tips were floppy.)
//! 2. **Halo**: every node within `tile_halo_hops` hops of a tile joins its sub-network, so
//!    nodes at a tile's edge are solved with their neighbours on both sides and adjacent
//!    tiles share a band of nodes. A halo node with fewer than three edges into the tile is
//!    left out: it would only add a free direction to the tile's problem (with them, most of
//!    the 100k city's tiles stalled after a first step that threw such nodes hundreds of
//!    metres, at 5–20 m median error).
//! 3. **Solve** each tile's sub-network ([`crate::solve::levelled::solve`]): its own virtual-anchor
//!    start, refinement and basin repair, in its own frame where it holds fewer than two
//!    anchors.
//! 4. **Stitch**: one motion per *piece* (a connected part of a tile's solution) from linear
//!    least squares over the nodes pieces share (each node's own tile's estimate against the
//!    others') and, with two or more, the hard anchors, Huber-reweighted: first with
//!    `(cos θ, sin θ)` as unknowns, then θ normalised and the translations solved again. A
//!    per-piece affine map instead fitted the tiles' stretch (0.2–0.8 %) but stitched worse
//!    (1.81 against 1.22 m median). Each node takes its own tile's estimate, moved; a single
//!    anchor then moves the map onto itself (SPEC: it pegs translation only).

use crate::model::geometry::{rot_z, Vec3};
use crate::model::network::Network;
use crate::solve::clock::{Clock, Deadline};
use crate::solve::config::SolverConfig;
use crate::solve::levelled::Analysis;
use crate::solve::report::{ComponentReport, NodePose, RefinementEnd, Solution, Stage, StageObserver, UnplacedReason};
use nalgebra::{DMatrix, DVector};
use std::collections::VecDeque;

/// Hop distance of unreached nodes.
const FAR: u32 = u32::MAX;

/// Node neighbours (node indices), from the edges.
fn neighbours(net: &Network) -> Vec<Vec<usize>> {
    let mut adj = vec![Vec::new(); net.node_count()];
    for e in &net.edges {
        adj[e.a].push(e.b);
        adj[e.b].push(e.a);
    }
    adj
}

/// Hop distances from `sources` over nodes where `inside` holds, at most `depth` hops
/// (`FAR` beyond or unreached); `dist` is overwritten for the visited nodes only, so the
/// caller resets what it reads. Returns the visited nodes in BFS order.
fn bfs(
    adj: &[Vec<usize>],
    sources: &[usize],
    inside: &dyn Fn(usize) -> bool,
    depth: u32,
    dist: &mut [u32],
) -> Vec<usize> {
    let mut order = Vec::new();
    let mut queue = VecDeque::new();
    for &s in sources {
        if dist[s] != 0 {
            dist[s] = 0;
            order.push(s);
            queue.push_back(s);
        }
    }
    while let Some(i) = queue.pop_front() {
        let d = dist[i];
        if d >= depth {
            continue;
        }
        for &j in &adj[i] {
            if inside(j) && dist[j] > d + 1 {
                dist[j] = d + 1;
                order.push(j);
                queue.push_back(j);
            }
        }
    }
    order
}

/// The tiles' `[large] damping_floor`: near a tile's cut, a node the start misplaced can have
/// every residual beyond the robust kernel's threshold, and with the default floor it was not
/// damped at all (100k city, seed 2: two of twelve tiles stalled after one or two iterations,
/// 10 % too small, stitched median 2.27 m; with this floor none did, 1.24 m). On whole
/// networks it made no difference worth a change of the default (10k / 100k city: median
/// 0.476 / 0.535 m either way, p90 0.821 / 0.954 against 0.822 / 0.981 m).
const TILE_DAMPING_FLOOR: f64 = 1e-3;

/// Edges into its tile a halo node needs.
const MIN_HALO_EDGES: usize = 3;

/// Landmarks of the rough map the tiles are cut from.
const LANDMARKS: usize = 8;

/// A rough horizontal map of `component` (its nodes, connected): landmark MDS over hop counts
/// (de Silva and Tenenbaum) — [`LANDMARKS`] nodes spread by farthest-point sampling, placed by
/// classical MDS of their hop distances, every other node by the linear formula from its
/// squared hop distances to them. Coordinates in hops along the map's two principal axes
/// (the first the longer); good to a few hops, which is all a cut needs.
fn rough_map(adj: &[Vec<usize>], component: &[usize], dist: &mut [u32]) -> Vec<[f64; 2]> {
    let hops = |from: usize, dist: &mut [u32]| -> Vec<f64> {
        for &i in component {
            dist[i] = FAR;
        }
        bfs(adj, &[from], &|_| true, FAR - 1, dist);
        component.iter().map(|&i| if dist[i] == FAR { 0.0 } else { dist[i] as f64 }).collect()
    };
    let far = |d: &[f64]| (0..d.len()).max_by(|&a, &b| d[a].total_cmp(&d[b])).unwrap_or(0);
    let d0 = hops(component[0], dist);
    let mut picks = vec![far(&d0)];
    let mut from = vec![hops(component[picks[0]], dist)];
    let mut nearest = from[0].clone();
    while picks.len() < LANDMARKS.min(component.len()) {
        let next = far(&nearest);
        if nearest[next] <= 0.0 {
            break;
        }
        let d = hops(component[next], dist);
        nearest.iter_mut().zip(&d).for_each(|(m, &v)| *m = m.min(v));
        picks.push(next);
        from.push(d);
    }
    let m = picks.len();
    let sq = DMatrix::<f64>::from_fn(m, m, |a, b| from[a][picks[b]].powi(2));
    let centre = DMatrix::<f64>::identity(m, m) - DMatrix::<f64>::from_element(m, m, 1.0 / m as f64);
    let eig = nalgebra::SymmetricEigen::new(-0.5 * &centre * &sq * &centre);
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let mean_sq: Vec<f64> = (0..m).map(|a| (0..m).map(|b| sq[(b, a)]).sum::<f64>() / m as f64).collect();
    let axis = |k: usize| -> Vec<f64> {
        let c = order[k.min(m - 1)];
        let l = eig.eigenvalues[c];
        (0..m).map(|a| if l > 1e-9 { eig.eigenvectors[(a, c)] / l.sqrt() } else { 0.0 }).collect()
    };
    let (ax, ay) = (axis(0), axis(1));
    (0..component.len())
        .map(|i| {
            let (mut x, mut y) = (0.0, 0.0);
            for a in 0..m {
                let dev = 0.5 * (mean_sq[a] - from[a][i].powi(2));
                x += ax[a] * dev;
                y += ay[a] * dev;
            }
            [x, y]
        })
        .collect()
}

/// Cuts `component` into about `parts` tiles of equal size, a grid over its rough map
/// ([`rough_map`]): strips of equal counts across the longer axis, each cut into cells of
/// equal counts, as many each way as keeps the cells near-square.
fn grid(adj: &[Vec<usize>], component: &[usize], parts: usize, dist: &mut [u32]) -> Vec<Vec<usize>> {
    let map = rough_map(adj, component, dist);
    let spread = |k: usize| {
        let mean = map.iter().map(|p| p[k]).sum::<f64>() / map.len() as f64;
        (map.iter().map(|p| (p[k] - mean).powi(2)).sum::<f64>() / map.len() as f64).sqrt()
    };
    let ratio = spread(0) / spread(1).max(1e-9);
    let strips = ((parts as f64 * ratio).sqrt().round() as usize).clamp(1, parts);
    let cells = parts.div_ceil(strips);
    let mut by_x: Vec<usize> = (0..component.len()).collect();
    by_x.sort_by(|&a, &b| map[a][0].total_cmp(&map[b][0]));
    let mut tiles = Vec::with_capacity(strips * cells);
    for s in 0..strips {
        let mut strip = by_x[by_x.len() * s / strips..by_x.len() * (s + 1) / strips].to_vec();
        strip.sort_by(|&a, &b| map[a][1].total_cmp(&map[b][1]));
        for c in 0..cells {
            let cell = &strip[strip.len() * c / cells..strip.len() * (c + 1) / cells];
            if !cell.is_empty() {
                tiles.push(cell.iter().map(|&k| component[k]).collect());
            }
        }
    }
    tiles
}

/// One tile: its members, its own nodes first (`own` of them, sorted), then its halo.
pub(crate) struct Tile {
    pub members: Vec<usize>,
    pub own: usize,
}

/// The tiles of `component` (its nodes, connected; `adj`: [`neighbours`]).
pub(crate) fn tiles(adj: &[Vec<usize>], component: &[usize], tile_nodes: usize, halo_hops: u32) -> Vec<Tile> {
    let n = adj.len();
    let mut dist = vec![FAR; n];
    let parts = component.len().div_ceil(tile_nodes.max(1)).max(1);
    grid(adj, component, parts, &mut dist)
        .into_iter()
        .map(|mut core: Vec<usize>| {
            core.sort_unstable();
            dist.iter_mut().for_each(|d| *d = FAR);
            let reached = bfs(adj, &core, &|_| true, halo_hops, &mut dist);
            let mut halo: Vec<usize> = reached.into_iter().filter(|&i| dist[i] > 0).collect();
            // a halo node keeps its place while three of its edges stay in the tile: one cut
            // off from most of its peers would only add a free direction to the tile's problem
            loop {
                let dropped: Vec<usize> = halo
                    .iter()
                    .copied()
                    .filter(|&i| adj[i].iter().filter(|&&j| dist[j] != FAR).count() < MIN_HALO_EDGES)
                    .collect();
                if dropped.is_empty() {
                    break;
                }
                for &i in &dropped {
                    dist[i] = FAR;
                }
                halo.retain(|&i| dist[i] != FAR);
            }
            let own = core.len();
            let mut members = core;
            members.extend(halo);
            Tile { members, own }
        })
        .collect()
}

/// One tile's solution, in network indices: per member, its pose where placed (its
/// `subgraph` the tile's *piece*: a connected part of the tile's solution).
struct TileSolution {
    members: Vec<usize>,
    own: usize,
    poses: Vec<Option<NodePose>>,
    report: Vec<ComponentReport>,
}

/// A stitched piece's motion: `x ↦ Rz(yaw)·x + t` (the IMU levels every tile alike).
#[derive(Clone, Copy)]
struct Motion {
    yaw: f64,
    t: Vec3,
}

impl Motion {
    fn apply(&self, x: Vec3) -> Vec3 {
        rot_z(self.yaw) * x + self.t
    }
}

/// Holds unknowns `at..at + values.len()` of `h·u = g` at `values`: their columns move to the
/// right-hand side, their rows and columns become the identity's.
fn fix(h: &mut DMatrix<f64>, g: &mut DVector<f64>, at: usize, values: &[f64]) {
    let dim = g.len();
    for (k, &v) in values.iter().enumerate() {
        let c = at + k;
        for r in 0..dim {
            g[r] -= h[(r, c)] * v;
            h[(r, c)] = 0.0;
            h[(c, r)] = 0.0;
        }
    }
    for (k, &v) in values.iter().enumerate() {
        h[(at + k, at + k)] = 1.0;
        g[at + k] = v;
    }
}

/// A network's largest component solved by tiles.
pub struct Tiled {
    /// The largest component's poses and report (the network's node and edge counts).
    pub solution: Solution,
    /// The nodes outside it, in increasing order: the caller solves them as a network of their
    /// own and merges them in.
    pub rest: Vec<usize>,
}

/// Solves the largest component of `net` by tiles when it has at least `[large]
/// tiled_min_nodes` nodes (module docs); `None` otherwise, and the caller solves `net` whole.
pub fn solve(net: &Network, cfg: &SolverConfig, obs: &mut dyn StageObserver, clock: &dyn Clock) -> Option<Tiled> {
    let large = &cfg.large;
    let n = net.node_count();
    let min_nodes = large.tiled_min_nodes.max(2 * large.tile_nodes);
    if large.tile_nodes == 0 || n < min_nodes {
        return None;
    }
    // the largest component
    let (comp, count) = crate::solve::levelled::components(net);
    let mut size = vec![0usize; count];
    for &c in comp.iter().filter(|&&c| c != usize::MAX) {
        size[c] += 1;
    }
    let main = (0..count).max_by_key(|&c| size[c])?;
    if size[main] < min_nodes {
        return None;
    }
    let biggest: Vec<usize> = (0..n).filter(|&i| comp[i] == main).collect();
    let adj = neighbours(net);
    let t0 = clock.now_s();
    obs.enter(Stage::Init);
    obs.step("tiles", 0, 1, None);
    let tiling = tiles(&adj, &biggest, large.tile_nodes, large.tile_halo_hops);
    tracing::debug!(ms = clock.ms_since(t0), tiles = tiling.len(), "tiles cut");
    obs.leave(Stage::Init);

    // each tile on its own; the map-wide stages that only pay at this size stay off
    let mut sub_cfg = cfg.clone();
    sub_cfg.large.tile_nodes = 0;
    sub_cfg.large.damping_floor = sub_cfg.large.damping_floor.max(TILE_DAMPING_FLOOR);
    if biggest.len() > large.repair_passes_max_nodes {
        sub_cfg.large.repair_passes_max_nodes = 0;
    }
    if biggest.len() > large.uncertainty_max_nodes {
        sub_cfg.large.uncertainty_max_nodes = 0;
    }
    let deadline = Deadline::from(large.time_budget_s, t0);
    obs.enter(Stage::Refine);
    let solved = solve_tiles(net, &sub_cfg, &tiling, deadline, obs, clock);
    let t_stitch = clock.now_s();
    // the anchors, hard or soft (a survey's centimetres are nothing to a tile's metre)
    let hard: Vec<(usize, Vec3)> =
        net.anchors.iter().filter(|(&i, _)| comp[i] == main).map(|(&i, a)| (i, a.position)).collect();
    let (motions, pieces) = stitch(n, &solved, &hard);
    tracing::debug!(ms = clock.ms_since(t_stitch), pieces, "tiles stitched");
    obs.leave(Stage::Refine);

    let mut sol = merge(net, (&biggest, &comp), &solved, &motions, &hard);
    // everything outside the largest component: the caller's, to solve as a network of its own
    let in_biggest = |i: usize| biggest.binary_search(&i).is_ok();
    let rest: Vec<usize> = (0..n).filter(|&i| !in_biggest(i)).collect();
    sol.report.nodes = n;
    sol.report.edges = net.edges.len();
    sol.report.tiles = tiling.len();
    Some(Tiled { solution: sol, rest })
}

/// Solves every tile, on as many threads as rayon has, the largest first; reports each as it
/// ends. Under a deadline, a tile gets an equal share of what is left for the tiles not yet
/// started.
fn solve_tiles(
    net: &Network,
    cfg: &SolverConfig,
    tiling: &[Tile],
    deadline: Option<Deadline>,
    obs: &mut dyn StageObserver,
    clock: &dyn Clock,
) -> Vec<TileSolution> {
    let count = tiling.len();
    let workers = rayon::current_num_threads().clamp(1, count.max(1));
    let mut queue: Vec<usize> = (0..count).collect();
    queue.sort_by_key(|&t| std::cmp::Reverse(tiling[t].members.len()));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let (send, receive) = std::sync::mpsc::channel();
    let mut out: Vec<Option<TileSolution>> = (0..count).map(|_| None).collect();
    std::thread::scope(|scope| {
        for _ in 0..workers {
            let send = send.clone();
            let (queue, next) = (&queue, &next);
            scope.spawn(move || loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(&t) = queue.get(k) else { break };
                let mut cfg = cfg.clone();
                if let Some(d) = deadline {
                    let waves = (count - k).div_ceil(workers) as f64;
                    let left = d.left_s(clock.now_s());
                    cfg.large.time_budget_s = Some(left / waves);
                }
                let solved = solve_tile(net, &cfg, &tiling[t], clock);
                if send.send((t, solved)).is_err() {
                    break;
                }
            });
        }
        drop(send);
        for (done, (t, solved)) in receive.iter().enumerate() {
            obs.step("tiles solved", done + 1, count, None);
            out[t] = Some(solved);
        }
    });
    out.into_iter().flatten().collect()
}

fn solve_tile(net: &Network, cfg: &SolverConfig, Tile { members, own }: &Tile, clock: &dyn Clock) -> TileSolution {
    let t = clock.now_s();
    let sub = net.induced(members);
    let sol = crate::solve::levelled::solve(
        &sub,
        cfg,
        None,
        &mut crate::solve::report::Quiet,
        clock,
        &mut Analysis::default(),
    );
    let mut poses: Vec<Option<NodePose>> = vec![None; members.len()];
    // (a member without an edge in the tile — an anchor whose peers were all pruned from the
    // halo — is no piece's)
    let pieces = sol.report.components.len();
    for p in sol.poses.into_iter().filter(|p| p.subgraph < pieces) {
        poses[p.node] = Some(NodePose { node: members[p.node], ..p });
    }
    let main = sol.report.components.iter().max_by_key(|c| c.nodes);
    tracing::debug!(
        ms = clock.ms_since(t),
        own,
        members = members.len(),
        iterations = main.map_or(0, |c| c.lm_iterations),
        "tile solved"
    );
    TileSolution { members: members.clone(), own: *own, poses, report: sol.report.components }
}

/// The unknowns of one round of the stitch, per piece.
#[derive(Clone, Copy, PartialEq)]
enum Round {
    /// `(c, s, tx, ty)`: a point's world position is `(c·x − s·y + tx, s·x + c·y + ty)`,
    /// linear in them; `(c, s)` normalised afterwards.
    Similarity,
    /// `(tx, ty)`, the yaw held: after the normalisation the translations no longer fit.
    Translation,
}

impl Round {
    fn dim(self) -> usize {
        match self {
            Round::Similarity => 4,
            Round::Translation => 2,
        }
    }
    /// The rows of a point's horizontal world position in its piece's unknowns...
    fn rows(self, x: Vec3) -> [[f64; 4]; 2] {
        match self {
            Round::Similarity => [[x.x, -x.y, 1.0, 0.0], [x.y, x.x, 0.0, 1.0]],
            Round::Translation => [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]],
        }
    }
    /// ...and the part of it they do not carry (the height always: the vertical unknown is
    /// the piece's `tz` alone).
    fn known(self, m: &Motion, x: Vec3) -> Vec3 {
        match self {
            Round::Similarity => Vec3::new(0.0, 0.0, x.z),
            Round::Translation => rot_z(m.yaw) * x,
        }
    }
    fn motion(self, was: &Motion, u: &[f64], tz: f64) -> Motion {
        match self {
            Round::Similarity => Motion { yaw: u[1].atan2(u[0]), t: Vec3::new(u[2], u[3], tz) },
            Round::Translation => Motion { yaw: was.yaw, t: Vec3::new(u[0], u[1], tz) },
        }
    }
}

/// The stitch's rounds: unweighted, then Huber-reweighted from the last round's motions.
const ROUNDS: [(Round, bool); 4] =
    [(Round::Similarity, false), (Round::Similarity, true), (Round::Translation, true), (Round::Translation, true)];

/// Residual scale (m) of the stitch's Huber reweighting. Redescending weights did worse on the
/// 100k city: Cauchy at this scale (the shared bands' 1–1.5 m disagreement is no outlier:
/// medians 1.26 / 1.12 / 1.87 / 1.50 m on seeds 1 and 2 with 15 anchors and with one, against
/// 1.19 / 1.13 / 1.75 / 1.03 m), and leaving out nodes beyond 10 m (one anchor: 309 and 64 m,
/// the first round's motions too far off for a cut).
const STITCH_DELTA_M: f64 = 1.0;

/// A hard anchor's weight in the stitch, against a shared node's 1. A tile's nodes near its
/// edge are off by a metre or so in the same direction (the band two tiles share disagrees by
/// 0.5–1.5 m on average, each tile aligned to the truth), so the hundreds of shared nodes of a
/// pair carry less than their count says. 100k city, 15 anchors, seeds 1 and 2, median m:
/// 1.13 / 1.00 at 3, 1.01 / 1.03 at 10, 0.94 / 0.96 at 30, 0.93 / 0.85 at 100, 1.07 / 0.81 at
/// 300, 1.63 / 0.85 at 1,000.
const ANCHOR_WEIGHT: f64 = 100.0;

/// Shared nodes two pieces need to be tied together.
const MIN_SHARED: usize = 3;

/// The motion of every piece (indexed by tile, then by the tile's piece id) that best maps the
/// nodes pieces share onto each other and the hard anchors onto their positions (module
/// docs). Each shared node ties its own tile's estimate to the others' (two halo estimates of
/// one node, both near a tile's edge, are not compared). Without two hard anchors the largest
/// piece keeps its place. Returns the motions (`None`: a piece nothing ties to the rest) and
/// how many pieces there were.
fn stitch(n: usize, tiles: &[TileSolution], hard: &[(usize, Vec3)]) -> (Vec<Vec<Option<Motion>>>, usize) {
    // pieces numbered across tiles
    let mut first = Vec::with_capacity(tiles.len());
    let mut count = 0;
    for t in tiles {
        first.push(count);
        count += t.report.len();
    }
    // every node's estimates (piece, position), its own tile's first
    let mut seen: Vec<Vec<(usize, Vec3)>> = vec![Vec::new(); n];
    let mut own = vec![false; n];
    for (t, tile) in tiles.iter().enumerate() {
        for (l, &i) in tile.members.iter().enumerate() {
            let Some(p) = tile.poses[l].as_ref() else { continue };
            let e = (first[t] + p.subgraph, p.position);
            if l < tile.own {
                seen[i].insert(0, e);
                own[i] = true;
            } else {
                seen[i].push(e);
            }
        }
    }
    // a node's own estimate against each other tile's
    let pairs = |i: usize| {
        let est = &seen[i];
        let mine = est.first().copied().filter(|_| own[i]);
        mine.into_iter().flat_map(move |m| est[1..].iter().filter(move |e| e.0 != m.0).map(move |&e| (m, e)))
    };
    let mut size = vec![0usize; count];
    for est in &seen {
        for &(p, _) in est {
            size[p] += 1;
        }
    }
    let reference = (0..count).max_by_key(|&p| size[p]).unwrap_or(0);
    let anchored = hard.len() >= 2;
    let mut motion = vec![Motion { yaw: 0.0, t: Vec3::zeros() }; count];
    for (round, reweighted) in ROUNDS {
        let dim = round.dim();
        let mut h = DMatrix::<f64>::zeros(dim * count, dim * count);
        let mut g = DVector::<f64>::zeros(dim * count);
        let mut hz = DMatrix::<f64>::zeros(count, count);
        let mut gz = DVector::<f64>::zeros(count);
        // one residual `world_p(x) − world_q(y)` (`q` None: `world_p(x) − target`)
        let mut add = |(p, x): (usize, Vec3), q: Option<(usize, Vec3)>, target: Vec3, scale: f64| {
            let r = (motion[p].apply(x) - q.map_or(target, |(q, y)| motion[q].apply(y))).norm();
            let w = scale * if reweighted && r > STITCH_DELTA_M { STITCH_DELTA_M / r } else { 1.0 };
            let mut terms = vec![(p, round.rows(x), 1.0)];
            let mut offset = round.known(&motion[p], x);
            match q {
                Some((q, y)) => {
                    terms.push((q, round.rows(y), -1.0));
                    offset -= round.known(&motion[q], y);
                }
                None => offset -= target,
            }
            for &(u, a, su) in &terms {
                for &(v, b, sv) in &terms {
                    for axis in 0..2 {
                        for r in 0..dim {
                            for c in 0..dim {
                                h[(dim * u + r, dim * v + c)] += w * su * sv * a[axis][r] * b[axis][c];
                            }
                        }
                    }
                    hz[(u, v)] += w * su * sv;
                }
                for axis in 0..2 {
                    for r in 0..dim {
                        g[dim * u + r] -= w * su * a[axis][r] * offset[axis];
                    }
                }
                gz[u] -= w * su * offset.z;
            }
        };
        for i in 0..n {
            for (a, b) in pairs(i) {
                add(a, Some(b), Vec3::zeros(), 1.0);
            }
        }
        // (a single anchor is no frame: the map is moved onto it afterwards)
        for &(i, at) in hard.iter().filter(|_| anchored) {
            for &e in &seen[i] {
                add(e, None, at, ANCHOR_WEIGHT);
            }
        }
        if !anchored {
            // the reference piece keeps its place: its unknowns eliminated
            let keep = motion[reference];
            match round {
                Round::Similarity => fix(&mut h, &mut g, dim * reference, &[1.0, 0.0, 0.0, 0.0]),
                Round::Translation => fix(&mut h, &mut g, dim * reference, &[keep.t.x, keep.t.y]),
            }
            fix(&mut hz, &mut gz, reference, &[keep.t.z]);
        }
        // pieces nothing ties in get a tiny pull to the identity, and are dropped below
        for d in 0..dim * count {
            h[(d, d)] += 1e-9 * (1.0 + h[(d, d)]);
        }
        for d in 0..count {
            hz[(d, d)] += 1e-9 * (1.0 + hz[(d, d)]);
        }
        let (Some(u), Some(z)) = (h.cholesky().map(|c| c.solve(&g)), hz.cholesky().map(|c| c.solve(&gz))) else {
            break;
        };
        for p in 0..count {
            motion[p] = round.motion(&motion[p], &u.as_slice()[dim * p..dim * (p + 1)], z[p]);
        }
    }
    // a piece is tied in when a chain of pieces, each pair sharing `MIN_SHARED` nodes or
    // more, joins it to the reference piece or (anchored) to two hard anchors
    let mut shared = std::collections::HashMap::<(usize, usize), usize>::new();
    for i in 0..n {
        for ((p, _), (q, _)) in pairs(i) {
            *shared.entry((p.min(q), p.max(q))).or_default() += 1;
        }
    }
    let mut sets = petgraph::unionfind::UnionFind::<usize>::new(count);
    for (&(p, q), &k) in &shared {
        if k >= MIN_SHARED {
            sets.union(p, q);
        }
    }
    let mut anchors_in = vec![std::collections::HashSet::new(); count];
    for &(i, _) in hard {
        for &(p, _) in &seen[i] {
            anchors_in[sets.find(p)].insert(i);
        }
    }
    let linked = |p: usize| if anchored { anchors_in[sets.find(p)].len() >= 2 } else { sets.equiv(p, reference) };
    let motions = tiles
        .iter()
        .enumerate()
        .map(|(t, tile)| (0..tile.report.len()).map(|c| linked(first[t] + c).then_some(motion[first[t] + c])).collect())
        .collect();
    (motions, count)
}

/// The stitched map of the largest component: every node from its own tile (or, where that
/// left it unplaced, the first tile that placed it), moved by its piece's motion.
fn merge(
    net: &Network,
    (component, comp): (&[usize], &[usize]),
    tiles: &[TileSolution],
    motions: &[Vec<Option<Motion>>],
    hard: &[(usize, Vec3)],
) -> Solution {
    let n = net.node_count();
    let anchored = hard.len() >= 2;
    let mut best: Vec<Option<NodePose>> = vec![None; n];
    let mut from_own = vec![false; n];
    for (t, tile) in tiles.iter().enumerate() {
        for (l, &i) in tile.members.iter().enumerate() {
            let own = l < tile.own;
            if from_own[i] || (!own && best[i].is_some()) {
                continue;
            }
            let Some(p) = tile.poses[l].as_ref() else { continue };
            let Some(m) = motions[t].get(p.subgraph).copied().flatten() else {
                continue;
            };
            let position = match net.anchors.get(&i) {
                Some(a) if anchored && a.std_m == 0.0 => a.position,
                _ => m.apply(p.position),
            };
            best[i] = Some(NodePose {
                node: i,
                position,
                rotation: p.rotation.map(|r| rot_z(m.yaw) * r),
                subgraph: 0,
                anchored,
                ..p.clone()
            });
            from_own[i] = own;
        }
    }
    let mut sol = Solution::default();
    let mut report = ComponentReport {
        id: 0,
        nodes: component.len(),
        anchors: component.iter().filter(|i| net.anchors.contains_key(i)).count(),
        anchored,
        ..Default::default()
    };
    let mut degree = vec![0usize; n];
    for e in &net.edges {
        degree[e.a] += 1;
        degree[e.b] += 1;
    }
    let inside: Vec<&crate::model::network::Edge> =
        net.edges.iter().filter(|e| comp[e.a] == comp[component[0]]).collect();
    report.edges = inside.len();
    sol.report.bearings_used =
        inside.iter().map(|e| usize::from(e.bearing_ab.is_some()) + usize::from(e.bearing_ba.is_some())).sum();
    // one anchor: translation onto it (SPEC: it pegs translation only)
    if let [(a, at)] = hard {
        if let Some(x) = best[*a].as_ref().map(|p| p.position) {
            let shift = at - x;
            best.iter_mut().flatten().for_each(|p| p.position += shift);
        }
    }
    for &i in component {
        match best[i].take() {
            Some(p) => {
                report.placed_by_angles += 1;
                sol.poses.push(p);
            }
            None => sol.report.unplaced.push((i, UnplacedReason::Underdetermined { ranges: degree[i] })),
        }
    }
    // the tiles' refinements: the longest, and how it ended
    let mains: Vec<&ComponentReport> = tiles.iter().filter_map(|t| t.report.iter().max_by_key(|c| c.nodes)).collect();
    if let Some(longest) = mains.iter().max_by_key(|c| c.lm_iterations) {
        report.lm_iterations = longest.lm_iterations;
        report.refinement = longest.refinement;
    }
    if let Some(end) = mains.iter().find_map(|c| match &c.refinement {
        Some(e @ RefinementEnd::TimeBudget { .. }) => Some(*e),
        _ => None,
    }) {
        report.refinement = Some(end);
    }
    report.clusters = mains.iter().map(|c| c.clusters).sum();
    report.reciprocal_outliers = mains.iter().map(|c| c.reciprocal_outliers).sum();
    report.initial_cost = mains.iter().map(|c| c.initial_cost).sum();
    report.final_cost = mains.iter().map(|c| c.final_cost).sum();
    sol.report.components = vec![report];
    sol
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A city network of `nodes` and its nodes' true positions.
    fn city(nodes: usize) -> (Network, Vec<Vec3>) {
        let cfg = SolverConfig::default();
        let sc = crate::sim::simulate(&crate::sim::city(nodes, 15, 1).unwrap()).unwrap();
        let net = Network::from_records(&sc.records, &cfg.measurement);
        let truth: std::collections::HashMap<String, Vec3> =
            sc.truth_poses().into_iter().map(|t| (t.id.clone(), Vec3::new(t.x, t.y, t.z))).collect();
        let at = net.ids.iter().map(|id| truth[id]).collect();
        (net, at)
    }

    #[test]
    fn the_tiles_cover_the_component_once_and_their_halos_join_them() {
        let (net, at) = city(3000);
        let adj = neighbours(&net);
        let component: Vec<usize> = (0..net.node_count()).filter(|&i| !adj[i].is_empty()).collect();
        let tiling = tiles(&adj, &component, 1000, 2);
        assert!(tiling.len() >= 3, "{} tiles", tiling.len());
        // every node is one tile's own, and the tiles are of one size
        let mut owner = vec![usize::MAX; net.node_count()];
        for (t, tile) in tiling.iter().enumerate() {
            for &i in &tile.members[..tile.own] {
                assert_eq!(owner[i], usize::MAX, "node {i} in two tiles");
                owner[i] = t;
            }
        }
        assert!(component.iter().all(|&i| owner[i] != usize::MAX));
        let sizes: Vec<usize> = tiling.iter().map(|tile| tile.own).collect();
        assert!(sizes.iter().max().unwrap() - sizes.iter().min().unwrap() <= 1, "{sizes:?}");
        for (t, Tile { members, own }) in tiling.iter().enumerate() {
            let own = &members[..*own];
            // compact: a tile spans no more than twice a square of its area would (the city's
            // density is uniform)
            let (lo, hi) = own.iter().fold((Vec3::repeat(f64::MAX), Vec3::repeat(f64::MIN)), |(lo, hi), &i| {
                (lo.inf(&at[i]), hi.sup(&at[i]))
            });
            let side = (1500.0f64.powi(2) * own.len() as f64 / 100_000.0).sqrt();
            assert!(
                (hi - lo).x < 2.0 * side && (hi - lo).y < 2.0 * side,
                "tile {t}: {:?} against {side:.0} m",
                hi - lo
            );
            // the halo: others' nodes within two hops, each with three edges in the tile
            let inside: std::collections::HashSet<usize> = members.iter().copied().collect();
            assert!(own.windows(2).all(|w| w[0] < w[1]), "tile {t}'s own nodes unsorted");
            let halo = &members[own.len()..];
            assert!(!halo.is_empty(), "tile {t} has no halo");
            for &i in halo {
                assert_ne!(owner[i], t);
                assert!(adj[i].iter().filter(|j| inside.contains(j)).count() >= MIN_HALO_EDGES);
                let near = adj[i].iter().any(|&j| owner[j] == t || adj[j].iter().any(|&k| owner[k] == t));
                assert!(near, "halo node {i} of tile {t} is more than two hops from it");
            }
        }
    }

    /// A tile of the nodes `members` (the first `own` its own), its map the truth moved by `m`
    /// (what a tile solved in its own frame gives).
    fn tile(members: Vec<usize>, own: usize, at: &[Vec3], m: Motion) -> TileSolution {
        let poses = members
            .iter()
            .map(|&i| {
                Some(NodePose {
                    node: i,
                    position: m.apply(at[i]),
                    rotation: None,
                    roll_pitch: None,
                    std_m: None,
                    subgraph: 0,
                    anchored: false,
                })
            })
            .collect();
        let k = members.len();
        TileSolution { members, own, poses, report: vec![ComponentReport { nodes: k, ..Default::default() }] }
    }

    /// Three strips of a 60 × 20 grid of nodes, each sharing a 4-column band with the next, each
    /// in a frame of its own.
    fn strips() -> (Vec<Vec3>, Vec<TileSolution>, [Motion; 3]) {
        let at: Vec<Vec3> =
            (0..1200).map(|k| Vec3::new((k % 60) as f64 * 10.0, (k / 60) as f64 * 10.0, (k % 7) as f64)).collect();
        let column = |i: usize| i % 60;
        let frames = [
            Motion { yaw: 0.3, t: Vec3::new(5.0, -7.0, 1.0) },
            Motion { yaw: -1.2, t: Vec3::new(-40.0, 3.0, -2.0) },
            Motion { yaw: 2.5, t: Vec3::new(100.0, 60.0, 0.5) },
        ];
        let tiles = (0..3)
            .map(|s| {
                let own: Vec<usize> = (0..1200).filter(|&i| column(i) / 20 == s).collect();
                let halo: Vec<usize> = (0..1200)
                    .filter(|&i| column(i) / 20 != s && column(i) + 2 >= 20 * s && column(i) < 20 * (s + 1) + 2)
                    .collect();
                let k = own.len();
                tile([own, halo].concat(), k, &at, frames[s])
            })
            .collect();
        (at, tiles, frames)
    }

    /// Where the stitch puts every node: its own tile's estimate, moved.
    fn stitched(n: usize, tiles: &[TileSolution], motions: &[Vec<Option<Motion>>]) -> Vec<Option<Vec3>> {
        let mut x = vec![None; n];
        for (t, tile) in tiles.iter().enumerate() {
            for l in 0..tile.own {
                x[tile.members[l]] = motions[t][0].map(|m| m.apply(tile.poses[l].as_ref().unwrap().position));
            }
        }
        x
    }

    #[test]
    fn the_stitch_undoes_each_tiles_frame_onto_the_anchors() {
        let (at, tiles, _) = strips();
        let hard: Vec<(usize, Vec3)> = [0, 59, 1199, 630].iter().map(|&i| (i, at[i])).collect();
        let (motions, pieces) = stitch(at.len(), &tiles, &hard);
        assert_eq!(pieces, 3);
        for (i, x) in stitched(at.len(), &tiles, &motions).into_iter().enumerate() {
            assert!((x.unwrap() - at[i]).norm() < 1e-5, "node {i}: {:?} against {:?}", x, at[i]);
        }
    }

    #[test]
    fn without_anchors_the_largest_tile_keeps_its_frame() {
        let (at, mut tiles, frames) = strips();
        // the middle strip (the largest: two halos) keeps its frame; a halo node of the last
        // misplaced by 30 m pulls that strip by what Huber weights allow (0.21 m at its far end)
        let l = tiles[2].own + 1;
        let i = tiles[2].members[l];
        tiles[2].poses[l].as_mut().unwrap().position += Vec3::new(30.0, 0.0, 0.0);
        let (motions, _) = stitch(at.len(), &tiles, &[]);
        for (k, x) in stitched(at.len(), &tiles, &motions).iter().enumerate() {
            if k != i {
                let off = (x.unwrap() - frames[1].apply(at[k])).norm();
                assert!(off < 0.3, "node {k}: {off:.3} m off");
            }
        }
    }

    #[test]
    fn a_tile_sharing_no_nodes_with_the_rest_is_left_out() {
        let (at, mut tiles, _) = strips();
        // the last strip cut off: no halo of its own, and none of the others' reaching it
        let cut = tiles[2].own;
        tiles[2].members.truncate(cut);
        tiles[2].poses.truncate(cut);
        for t in &mut tiles[..2] {
            let keep: Vec<usize> = (0..t.members.len()).filter(|&l| l < t.own || t.members[l] % 60 < 40).collect();
            t.members = keep.iter().map(|&l| t.members[l]).collect();
            t.poses = keep.iter().map(|&l| t.poses[l].clone()).collect();
        }
        let (motions, _) = stitch(at.len(), &tiles, &[]);
        assert!(motions[0][0].is_some() && motions[1][0].is_some());
        assert!(motions[2][0].is_none(), "an untied tile got a motion");
    }
}
