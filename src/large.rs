//! The solver path for large networks (10⁴–10⁵ nodes): no random restarts and no
//! per-component search; every stage is a pass over the edges or one sparse factorisation.
//!
//! 1. **Orientation**: [`yaw_clusters`] (reciprocal angles) gives each node's yaw relative to
//!    its cluster, so orienting one node of a cluster orients all of it.
//! 2. **Global start** without random restarts: *virtual anchors* (Locate3D) — 24 nodes
//!    of the largest component spread by farthest-point sampling over range-path distance,
//!    placed horizontally by classical MDS of their path distances — then every node by
//!    multilateration from its path distances to them (DV-distance, corrected per reference by
//!    true over path distance). Coarse (path detours: metres to tens of metres) but global: no
//!    drift and no flips. MDS cannot tell a map from its mirror image; the bearings can (the
//!    mirror fits them worse). Without a component big enough, the hard anchors (≥ 3) are the
//!    references, else the incremental angle growth of [`crate::solver`].
//! 3. **Propagation** of what the start left out (other components, unreachable nodes): from a
//!    placed, oriented peer's bearing (`xᵢ = xⱼ + r̂ Rⱼ uⱼᵢ`), its own bearing once its cluster is
//!    oriented, or three placed ranges; orientations by Wahba, spread over reciprocal clusters.
//!    The map is then moved onto the hard anchors (yaw and translation, two or more). A node
//!    nothing reaches is reported underdetermined, never put at the origin.
//!    Then the **heights** from the bearings' elevations (`level_heights`): a bearing's
//!    vertical part does not depend on its observer's yaw, so one scalar sparse least squares
//!    gives every node its height before any yaw is known.
//! 4. **Refinement**: Levenberg–Marquardt over positions and yaws on the displacement form of
//!    the Locate3D objective, `Σ (‖dᵢⱼ‖ − r̂)²/σᵣ² + Σ ‖dᵢⱼ − r̂ Rᵢ uᵢⱼ‖²/(r̂σ_θ)²` (the angle term
//!    is `r̂²·½‖û − Ru‖²`-scaled, equal to Locate3D's `1 − cos θ` at `‖d‖ = r̂`), with the robust
//!    kernel as IRLS weights. One sparse Cholesky per iteration, so an iteration costs the
//!    edges plus one factorisation and long-wavelength errors — which sweeps of local updates
//!    would take hundreds of iterations to remove — go in one step. The normal equations are
//!    accumulated in node blocks straight into a lower-triangle pattern fixed for the whole
//!    refinement (`NodeSystem`), so ordering, symbolic analysis, factor storage and workspace
//!    are set up once. At 10⁵ nodes an iteration is bound by memory, not arithmetic: the nodes
//!    are numbered along a Z-order curve of the start and the residual terms sorted by their
//!    pair of nodes, so the assembly works where it just did, and the buffers (residual
//!    blocks, Hessian values) are reused from one iteration to the next. Roll and pitch come
//!    from the IMU (level when unknown); only yaw is estimated here. Once an iteration gains
//!    less than 5 % and its median node moved less than `relocation_step_m` (halfway at the
//!    latest), nodes whose residuals are far beyond their noise move to their best local
//!    candidate (multilateration, a peer's bearing of them, their mirror image through their
//!    peers' plane) if that halves their cost. It stops when an iteration gains less than
//!    `relative_tolerance` and its median node moved less than `step_tolerance_m`.
//! 5. **Uncertainty** (networks up to `uncertainty_max_nodes`): each node's `std_m = √tr Σᵢᵢ`,
//!    the exact marginal of the last Gauss–Newton information, read off its factor by selected
//!    inversion ([`crate::sparse::FixedPattern::inverse_diagonal`]).
//!
//! Gauge: the hard anchors where a component has two or more placed; otherwise its first placed
//! node (position and yaw), translated onto the single anchor if there is one (SPEC: one anchor
//! pegs translation only). `anchored` is true where two or more anchors fix the world frame.

use crate::geometry::{kabsch, rot_z, Mat3, Vec3};
use crate::network::Network;
use crate::orientation::{wahba, yaw_clusters, BearingPair, YawClusters};
use crate::solver::{
    ComponentReport, NodePose, PriorPose, RefinementEnd, Solution, SolverConfig, Stage, StageObserver, StartPoses,
    UnplacedReason,
};
use petgraph::unionfind::UnionFind;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LargeConfig {
    /// `solve` takes this path for networks with at least this many nodes (range-only solves
    /// keep the SMACOF baseline).
    pub min_nodes: usize,
    /// Levenberg–Marquardt iterations of the refinement.
    pub iterations: usize,
    /// ...of a refinement that starts from a prior covering the network (a warm solve that
    /// follows a known map; where the prior covers less than half, the start is cold and
    /// `iterations` apply).
    pub warm_iterations: usize,
    /// Whether such a warm refinement also moves nodes stuck in a wrong basin to their best
    /// local candidate, as a cold one does (a runtime whose basin checks do that turns it off).
    pub warm_relocation: bool,
    /// The refinement stops when an iteration lowers the cost by less than this fraction...
    pub relative_tolerance: f64,
    /// ...and (cold solves) its median node moved less than this (m). The cost alone stops too early: a
    /// long-wavelength distortion (the map bent across hundreds of metres) costs little, so
    /// removing it lowers the cost by a fraction of a percent an iteration while every node
    /// still moves tens of centimetres (100k city, seed 2: stopped with the median step at
    /// 0.32 m and rising, median error 0.81 m against 0.56 m once it had settled).
    pub step_tolerance_m: f64,
    /// The relocation (and first basin repair) of a cold solve waits until an iteration's median step is below
    /// this (m) as well as its gain below 5 % (or halfway): before the map has settled, a node
    /// far from its peers' fit is no sign of a wrong basin.
    pub relocation_step_m: f64,
    /// Cold solves: heights from the bearings' elevations before the refinement (see
    /// `level_heights`), instead of the start's one height for all.
    pub heights_from_elevations: bool,
    /// Robust kernel threshold (standard deviations) of the bearings of links no report
    /// flagged NLOS; the others, and every range, keep `robust_delta`, as do these when it is
    /// not set (the default). Wrong angles are already dropped by the field-of-view filter, so a
    /// LOS bearing 2–3σ off is mostly noise, and at city scale these few bearings are what
    /// tells a group of range-only nodes from its mirror image. Measured with 3 (docs/city-scale.md,
    /// "City scale: known gaps"): better tails at 10k (p90 −1 to −8 %, LOS RMSE −1 to −23 %), but
    /// 100k medians 2–3 % worse, so it is not the default.
    pub los_angle_delta: Option<f64>,
    /// After a cold refinement, re-solve the groups of nodes whose cost is far above the
    /// rest's (a group stuck in a wrong basin: folded or twisted as a whole, which no per-node
    /// move or Newton step undoes) on their own, with the nodes around them held as anchors,
    /// from two starts (grown inward from them, and mirrored through their plane: see
    /// `solve_group`); kept where the group's cost drops.
    pub repair_basins: bool,
    /// A node is a suspect when its cost exceeds this multiple of the median node's.
    pub repair_cost_factor: f64,
    /// Groups (suspects and their peers) larger than this are left as they are.
    pub repair_max_nodes: usize,
    /// Refinement iterations after a repair moved some group.
    pub repair_iterations: usize,
    /// Repairs once the refinement has converged or run out of iterations (one more always
    /// runs where the relocation does), each followed by up to `repair_iterations` global
    /// iterations...
    pub repair_passes: usize,
    /// ...in which a group neither start improves is also searched by the small-network
    /// solver's multi-start (its seed clusters, policies and SMACOF range start)...
    pub repair_search: bool,
    /// ...in networks up to this many nodes (beyond, a global iteration costs a second or more).
    pub repair_passes_max_nodes: usize,
    /// Suspects a group needs to be tried.
    pub repair_min_suspects: usize,
    /// In the search passes, a node with a range residual over this many standard deviations
    /// (on a link no report flagged NLOS) seeds a group of its own, whatever its cost: it, its
    /// peers, and every node with three edges or more into the group, grown to a fixpoint. This
    /// finds a rigid cluster turned about the node it hangs on, whose single suspect (the end
    /// of a misfit range) the groups of suspects never try. 0 turns it off.
    pub repair_gross_sigma: f64,
    /// ...at most this many such groups a pass, the largest residuals first...
    pub repair_gross_groups: usize,
    /// ...and a group that grows to this many nodes is dropped (its growth found no cluster
    /// hanging on a few nodes, only the dense rest of the network).
    pub repair_gross_max_nodes: usize,
    /// Networks up to this many nodes get each node's `std_m`: the marginal covariance of its
    /// position from the refinement's last Gauss–Newton information matrix (its factor's
    /// selected inversion: 0.11–0.13 s at 10⁴ nodes, 2.3 s and 340 MB at 10⁵); larger ones
    /// report none. 0 turns it off.
    pub uncertainty_max_nodes: usize,
    /// A solve's time budget (s, from the solve's start: orientation, start and refinement):
    /// the refinement stops before an iteration it expects — from the last one's time — to end
    /// past it, and reports [`RefinementEnd::TimeBudget`]. For a map by a deadline; results
    /// then depend on the machine's speed. Unset (the default): none.
    pub time_budget_s: Option<f64>,
    /// Cold solves of a network whose largest component has at least this many nodes go by
    /// tiles ([`crate::tiles`]): cut into tiles of about `tile_nodes` nodes, each solved on
    /// its own with a halo of `tile_halo_hops` hops, all stitched by their shared nodes and
    /// the hard anchors. Time and memory then grow linearly with the nodes; the map is less
    /// accurate than one solved whole (100k city, 15 anchors: 8.5 s, 0.4 GiB, median 0.93 m,
    /// against 12.9 s, 1.1 GiB, 0.54 m whole).
    pub tiled_min_nodes: usize,
    /// ...0 turns tiling off. Smaller tiles were no faster and worse (100k city: 2,500 nodes
    /// 7.6 m, 5,000 nodes 1.85 m median with a halo of 2 hops, against 1.19 m at 10,000).
    pub tile_nodes: usize,
    /// Halo depth (hops). 100k city, seeds 1 and 2, 15 anchors and 1 (anchor weight 10 in
    /// the stitch then): medians 1.19 / 1.13 / 1.75 / 1.03 m at 2 hops, 1.01 / 1.03 / 1.39 /
    /// 0.83 m at 3 (+0.6–0.8 s), 1.19 / 1.00 / 0.87 / 1.07 m at 4. The tiles' edges are where
    /// their maps are worst, and a wider halo moves the edge away from the nodes a tile keeps.
    pub tile_halo_hops: u32,
    /// The Levenberg–Marquardt damping of a variable is `λ·max(dᵢ, damping_floor·mean d)`,
    /// `d` the normal equations' diagonal; 0 (the default): `λ·max(dᵢ, 10⁻⁹)`. With next to
    /// no curvature (a node whose every residual the robust kernel has all but switched off)
    /// a variable is otherwise not damped at all: one such node took a 1.4 km step in a tile's
    /// first iteration, and every damping after it raised the cost (see `crate::tiles`, which
    /// sets 10⁻³ for its tiles).
    pub damping_floor: f64,
}

impl Default for LargeConfig {
    fn default() -> Self {
        Self {
            min_nodes: 250,
            iterations: 20,
            warm_iterations: 20,
            warm_relocation: true,
            relative_tolerance: 2e-3,
            step_tolerance_m: 0.05,
            relocation_step_m: 1.0,
            heights_from_elevations: true,
            los_angle_delta: None,
            repair_basins: true,
            repair_cost_factor: 8.0,
            repair_max_nodes: 200,
            repair_iterations: 4,
            repair_passes: 4,
            repair_search: true,
            repair_passes_max_nodes: 20_000,
            repair_min_suspects: 3,
            repair_gross_sigma: 6.0,
            repair_gross_groups: 32,
            repair_gross_max_nodes: 60,
            uncertainty_max_nodes: 20_000,
            time_budget_s: None,
            tiled_min_nodes: 50_000,
            tile_nodes: 10_000,
            tile_halo_hops: 3,
            damping_floor: 0.0,
        }
    }
}

/// One usable bearing: observer `i` sees peer `j` along `u_body` (its body frame).
#[derive(Clone, Copy)]
struct Obs {
    i: usize,
    j: usize,
    u_body: Vec3,
    range: f64,
    std_rad: f64,
    /// The robust kernel's threshold for it (σ): [`LargeConfig::los_angle_delta`] or `robust_delta`.
    delta: f64,
}

/// Every usable bearing of `net`, each end's, with its kernel threshold: a link no report
/// flagged NLOS takes [`LargeConfig::los_angle_delta`] when set, the rest `robust_delta`.
fn bearing_obs(net: &Network, cfg: &SolverConfig) -> Vec<Obs> {
    net.edges
        .iter()
        .flat_map(|e| {
            let delta = match cfg.large.los_angle_delta {
                Some(d) if e.nlos_reports == 0 => d,
                _ => cfg.robust_delta,
            };
            [(e.a, e.b, e.bearing_ab), (e.b, e.a, e.bearing_ba)].into_iter().filter_map(move |(i, j, b)| {
                b.map(|b| Obs { i, j, u_body: b.u_body, range: e.range_m, std_rad: b.std_rad, delta })
            })
        })
        .collect()
}

/// Positions and yaws as the stages leave them.
struct Estimate {
    x: Vec<Option<Vec3>>,
    /// Yaw (world) per oriented node; the rotation is `Rz(yaw)·leveling`.
    yaw: Vec<Option<f64>>,
    /// Held by the gauge: position, yaw.
    hold_x: Vec<bool>,
    hold_yaw: Vec<bool>,
}

/// A solve's `time_budget_s` counted from `from`: its deadline and the budget (s; negative
/// taken as 0, NaN or infinite as none to speak of).
pub(crate) fn time_budget(cfg: &LargeConfig, from: std::time::Instant) -> Option<(std::time::Instant, f64)> {
    cfg.time_budget_s.map(|s| {
        let s = if s.is_finite() { s.max(0.0) } else { 1e9 };
        (from + std::time::Duration::from_secs_f64(s), s)
    })
}

/// Connected components over the edges; `usize::MAX` for nodes without an edge.
pub(crate) fn components(net: &Network) -> (Vec<usize>, usize) {
    let n = net.node_count();
    let mut uf = UnionFind::<usize>::new(n);
    let mut degree = vec![0usize; n];
    for e in &net.edges {
        uf.union(e.a, e.b);
        degree[e.a] += 1;
        degree[e.b] += 1;
    }
    let labels = uf.into_labeling();
    let mut id = vec![usize::MAX; n];
    let mut of = vec![usize::MAX; n];
    let mut count = 0;
    for i in 0..n {
        if degree[i] == 0 {
            continue;
        }
        let r = labels[i];
        if id[r] == usize::MAX {
            id[r] = count;
            count += 1;
        }
        of[i] = id[r];
    }
    (of, count)
}

/// Solves `net` on the large-network path (module docs).
pub fn solve(net: &Network, cfg: &SolverConfig, obs: &mut dyn StageObserver) -> Solution {
    if let Some(sol) = crate::tiles::solve(net, cfg, obs) {
        return sol;
    }
    solve_from(net, cfg, None, obs, &mut Analysis::default())
}

/// The union of the patterns of a solve's normal equations and of the last one's may have at
/// most this many entries per entry of its own for the last analysis to be reused.
const ANALYSIS_SLACK: f64 = 1.25;

/// A refinement reuses the last analysis when the pattern lacks at most this share of its
/// entries (bearings that appeared since), compensated on the diagonal ([`Analysis`]). On the
/// campus leader's rounds (≈ 60,000 entries) it lacks 30 (median), 60 at most, and 9 in 10
/// solves reuse the analysis (with 0.5 % the lacking entries slowed a one-off solve's
/// convergence measurably; with none, a third of them did).
const ANALYSIS_DROP: f64 = 0.001;

/// The ordering and symbolic factorisation of the last refinement's normal equations, kept
/// for the next solve of a network that changes little (a leader's round after round, see
/// [`solve_warm_reusing`]; at 1,000 nodes the analysis is ≈ 5 ms of a ≈ 15 ms solve). The next
/// refinement reuses it when its own pattern lacks at most [`ANALYSIS_DROP`] of its entries
/// (bearings that appeared since); otherwise it analyses the union of both while that has at
/// most [`ANALYSIS_SLACK`] times its own entries (links that come and go between rounds then
/// cost no new analysis), else its own pattern. Entries the pattern has and the system not are
/// explicit zeros (the same matrix); entries the system has and the pattern not move to the
/// diagonal (a damped Newton step with the exact gradient: a sequence of warm solves still
/// converges to the same optimum, test
/// `a_sequence_of_solves_reuses_its_analysis_and_converges_as_fresh_solves`).
///
/// A sequence's solves lay their variables out by node id, each placed node with a yaw
/// estimate keeping its yaw variable even in a round without its own bearings (it then only
/// carries the damping), so that the layout — and with it the pattern — does not shift with
/// the network's node order or with bearings that come and go. One-off solves
/// ([`Analysis::default`]) keep the network's order.
#[derive(Default)]
pub struct Analysis {
    pattern: Option<crate::sparse::FixedPattern>,
    by_id: bool,
    reused: u64,
    analysed: u64,
}

impl Analysis {
    /// For a sequence of solves of one network that changes little.
    pub fn for_sequence() -> Self {
        Self { by_id: true, ..Self::default() }
    }
    /// Refinements that reused the last analysis, and those that analysed their pattern (or
    /// its union with the last one).
    pub fn counts(&self) -> (u64, u64) {
        (self.reused, self.analysed)
    }
}

/// Like [`solve`], started from `prior` (indexed like `net.ids`) when it places at least half
/// of the nodes that have edges: no global start is computed, what the prior misses is
/// propagated, and the prior's frame is kept (anchors, else its first node, hold the gauge).
pub fn solve_warm(
    net: &Network,
    cfg: &SolverConfig,
    prior: &[Option<PriorPose>],
    obs: &mut dyn StageObserver,
) -> Solution {
    solve_from(net, cfg, Some(prior), obs, &mut Analysis::default())
}

/// [`solve_warm`], reusing (and updating) `analysis`, the last refinement's symbolic
/// factorisation (see [`Analysis`]).
pub fn solve_warm_reusing(
    net: &Network,
    cfg: &SolverConfig,
    prior: &[Option<PriorPose>],
    obs: &mut dyn StageObserver,
    analysis: &mut Analysis,
) -> Solution {
    solve_from(net, cfg, Some(prior), obs, analysis)
}

fn solve_from(
    net: &Network,
    cfg: &SolverConfig,
    prior: Option<&[Option<PriorPose>]>,
    obs: &mut dyn StageObserver,
    analysis: &mut Analysis,
) -> Solution {
    let budget = time_budget(&cfg.large, std::time::Instant::now());
    let n = net.node_count();
    let (comp, ncomp) = components(net);
    let bearings = bearing_obs(net, cfg);
    let leveling: Vec<Mat3> = (0..n).map(|i| net.leveling(i)).collect();

    obs.enter(Stage::Orientation);
    let clusters = yaw_clusters(net);
    obs.leave(Stage::Orientation);

    obs.enter(Stage::Init);
    let t_init = std::time::Instant::now();
    obs.step("angle growth", 0, 2, None);
    let placed = |p: &[Option<PriorPose>]| {
        (0..n).filter(|&i| comp[i] != usize::MAX && p.get(i).is_some_and(Option::is_some)).count()
    };
    let with_edges = comp.iter().filter(|&&c| c != usize::MAX).count();
    let follows_prior = prior.is_some_and(|p| 2 * placed(p) >= with_edges && with_edges > 0);
    let start = match prior {
        Some(p) if follows_prior => Some((
            (0..n).map(|i| p.get(i).copied().flatten().map(|q| q.position)).collect(),
            (0..n).map(|i| p.get(i).copied().flatten().and_then(|q| q.rotation)).collect(),
        )),
        _ => range_start(net, &comp, &bearings, &leveling).or_else(|| crate::solver::angle_growth(net)),
    };
    tracing::debug!(ms = ms_since(t_init), "global start");
    obs.step("propagation", 1, 2, None);
    let mut est = grow(net, &clusters, &bearings, &leveling, &comp, ncomp, start);
    let anchored = anchor_gauge(net, &comp, ncomp, &mut est);
    if !follows_prior && cfg.large.heights_from_elevations {
        let t = std::time::Instant::now();
        level_heights(net, cfg, (&bearings, &leveling), &mut est);
        tracing::debug!(ms = ms_since(t), "heights from the elevations");
    }
    tracing::debug!(ms = t_init.elapsed().as_millis() as u64, "start and propagation");
    obs.leave(Stage::Init);

    obs.enter(Stage::Refine);
    let (max_iterations, relocation) = if follows_prior {
        (cfg.large.warm_iterations, cfg.large.warm_relocation)
    } else {
        (cfg.large.iterations, true)
    };
    let repair = cfg.large.repair_basins && !follows_prior;
    let (iterations, costs, position_vars, end) = refine(
        net,
        cfg,
        Pass { max_iterations, relocation, repair, cold: !follows_prior, budget },
        (&bearings, &leveling),
        &mut est,
        obs,
        analysis,
    );

    obs.leave(Stage::Refine);
    obs.enter(Stage::Uncertainty);
    let std_m = position_std(cfg, analysis, &position_vars);
    obs.leave(Stage::Uncertainty);

    // one anchor: translation onto it
    let mut shift = vec![Vec3::zeros(); ncomp];
    let mut anchors_in = vec![0usize; ncomp];
    for &i in net.anchors.keys() {
        if comp[i] != usize::MAX {
            anchors_in[comp[i]] += 1;
        }
    }
    for (&i, a) in &net.anchors {
        if comp[i] != usize::MAX && !anchored[comp[i]] && anchors_in[comp[i]] == 1 {
            if let Some(x) = est.x[i] {
                shift[comp[i]] = a.position - x;
            }
        }
    }
    let mut sol = Solution::default();
    sol.report.nodes = n;
    sol.report.edges = net.edges.len();
    sol.report.bearings_used = bearings.len();
    let mut reports: Vec<ComponentReport> = (0..ncomp)
        .map(|c| ComponentReport { id: c, anchors: anchors_in[c], anchored: anchored[c], ..Default::default() })
        .collect();
    let mut degree = vec![0usize; n];
    for e in &net.edges {
        reports[comp[e.a]].edges += 1;
        degree[e.a] += 1;
        degree[e.b] += 1;
    }
    for i in 0..n {
        let c = comp[i];
        if c == usize::MAX {
            match net.anchors.get(&i) {
                Some(a) => sol.poses.push(NodePose {
                    node: i,
                    position: a.position,
                    rotation: None,
                    roll_pitch: net.attitude.get(&i).copied(),
                    std_m: Some(a.std_m),
                    subgraph: ncomp,
                    anchored: true,
                }),
                None => sol.report.unplaced.push((i, UnplacedReason::NoUsableEdge)),
            }
            continue;
        }
        reports[c].nodes += 1;
        let Some(x) = est.x[i] else {
            sol.report.unplaced.push((i, UnplacedReason::Underdetermined { ranges: degree[i] }));
            continue;
        };
        reports[c].placed_by_angles += 1;
        sol.poses.push(NodePose {
            node: i,
            position: x + shift[c],
            rotation: est.yaw[i].map(|y| rot_z(y) * leveling[i]),
            roll_pitch: net.attitude.get(&i).copied(),
            std_m: match net.anchors.get(&i) {
                Some(a) if est.hold_x[i] => Some(a.std_m),
                _ => std_m.as_ref().and_then(|s| s[i]),
            },
            subgraph: c,
            anchored: anchored[c],
        });
    }
    if let Some(main) = reports.iter_mut().max_by_key(|r| r.nodes) {
        main.clusters = clusters.size.len();
        main.reciprocal_outliers = clusters.outlier_edges;
        main.lm_iterations = iterations;
        main.refinement = end;
        main.initial_cost = costs.0;
        main.final_cost = costs.1;
    }
    sol.report.components = reports;
    sol
}

/// With three or more hard anchors: every node's distance to each anchor along the shortest
/// range path (Dijkstra), corrected per anchor by the ratio of true to path distance between
/// anchors (DV-distance), then horizontal multilateration; height from the anchors' mean.
/// Coarse (path detours, errors of metres to tens of metres) but global: no drift, no flips.
fn range_start(net: &Network, comp: &[usize], bearings: &[Obs], leveling: &[Mat3]) -> Option<StartPoses> {
    let n = net.node_count();
    let paths = PathGraph::new(net, &net.adjacency());
    let mut anchors: Vec<(usize, Vec3)> =
        net.anchors.iter().filter(|(_, a)| a.std_m == 0.0).map(|(&i, a)| (i, a.position)).collect();
    anchors.sort_by_key(|a| a.0);
    anchors.truncate(32);
    let mut virtual_frame = false;
    let t = std::time::Instant::now();
    let dist: Vec<Vec<f64>> = match virtual_anchors(net, &paths, comp, VIRTUAL_ANCHORS) {
        Some((v, d)) => {
            anchors = v;
            virtual_frame = true;
            d
        }
        None if anchors.len() >= 3 => anchors.par_iter().map(|&(s, _)| paths.from(s)).collect(),
        None => return None,
    };
    tracing::debug!(ms = ms_since(t), references = anchors.len(), virtual_frame, "reference path distances");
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
type VirtualFrame = (Vec<(usize, Vec3)>, Vec<Vec<f64>>);

/// Reference points of the virtual frame.
const VIRTUAL_ANCHORS: usize = 24;

/// The range graph in compressed rows (each node's peers and range lengths side by side), for
/// the start's many shortest-path searches. Nodes are stored in breadth-first order, so a
/// node's peers sit near it in memory (the network's own order is arbitrary: at 10⁵ nodes the
/// searches spent most of their time waiting on memory).
struct PathGraph {
    offsets: Vec<usize>,
    peers: Vec<u32>,
    lengths: Vec<f64>,
    /// per node of the network, its place in the stored order
    place: Vec<u32>,
}

impl PathGraph {
    fn new(net: &Network, adj: &[Vec<usize>]) -> Self {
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
    fn from(&self, s: usize) -> Vec<f64> {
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
fn virtual_anchors(net: &Network, paths: &PathGraph, comp: &[usize], k: usize) -> Option<VirtualFrame> {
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
fn angle_misfit(net: &Network, bearings: &[Obs], leveling: &[Mat3], x: &[Option<Vec3>]) -> f64 {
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
fn grow(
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
                est.yaw[k] = Some(crate::geometry::wrap_angle(base + clusters.yaw_rad[k]));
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
                (nb.len() >= 3).then(|| crate::solver::multilaterate(&nb).0)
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

/// Heights from the bearings' elevations, before the refinement. A bearing's vertical part
/// depends on its observer's roll and pitch (the IMU's, or level) but not on its yaw, so
/// `zⱼ − zᵢ = r̂ (Lᵢ u)_z` is linear in the heights whatever the yaws: one scalar sparse least
/// squares over the network fixes the heights the range start could only guess (the mean of its
/// references'). Every range also says `|zⱼ − zᵢ| ≤ r̂`, kept as a weak pull together (σ = r̂),
/// which gives a node without bearings its peers' height. Held nodes (hard anchors, a
/// component's gauge node) keep theirs. Two passes: plain least squares, then the bearings
/// reweighted by the robust kernel at its heights (an NLOS bearing's elevation can be far off).
/// At 10⁵ nodes: ≈ 0.45 s (one ordering and symbolic analysis, two `f32` factorisations), and
/// the heights are within 0.66 m of the truth (median; p90 1.7 m) where the start's are 7 m off.
/// The refinement then starts ≈ 2× lower in cost and settles in a better basin
/// (docs/city-scale.md, "Heights from the elevations").
fn level_heights(net: &Network, cfg: &SolverConfig, (bearings, leveling): (&[Obs], &[Mat3]), est: &mut Estimate) {
    let n = net.node_count();
    let mut var = vec![usize::MAX; n];
    let mut dim = 0;
    for i in 0..n {
        if est.x[i].is_some() && !est.hold_x[i] {
            var[i] = dim;
            dim += 1;
        }
    }
    if dim == 0 {
        return;
    }
    // (node a, node b, measured z_b − z_a, σ, whether a bearing's)
    let mut terms: Vec<(usize, usize, f64, f64, bool)> = Vec::with_capacity(bearings.len() + net.edges.len());
    for b in bearings {
        if est.x[b.i].is_some() && est.x[b.j].is_some() {
            let dz = b.range * (leveling[b.i] * b.u_body).z;
            terms.push((b.i, b.j, dz, (b.range * b.std_rad).max(1e-3), true));
        }
    }
    for e in &net.edges {
        if est.x[e.a].is_some() && est.x[e.b].is_some() {
            terms.push((e.a, e.b, 0.0, e.range_m.max(0.1), false));
        }
    }
    // the lower triangle's pattern, (column, row) in column order: each variable's diagonal
    // and every pair some term joins; per term, its entries' places in it
    let mut entries: Vec<(usize, usize)> = (0..dim).map(|v| (v, v)).collect();
    for &(a, b, ..) in &terms {
        if var[a] != usize::MAX && var[b] != usize::MAX && var[a] != var[b] {
            entries.push((var[a].min(var[b]), var[a].max(var[b])));
        }
    }
    entries.sort_unstable();
    entries.dedup();
    let mut col_ptr = vec![0usize; dim + 1];
    for &(c, _) in &entries {
        col_ptr[c + 1] += 1;
    }
    for c in 0..dim {
        col_ptr[c + 1] += col_ptr[c];
    }
    let row_idx: Vec<usize> = entries.iter().map(|&(_, r)| r).collect();
    let slot = |va: usize, vb: usize| {
        if va == usize::MAX || vb == usize::MAX || va == vb {
            usize::MAX
        } else {
            entries.binary_search(&(va.min(vb), va.max(vb))).unwrap_or(usize::MAX)
        }
    };
    let slots: Vec<usize> = terms.iter().map(|&(a, b, ..)| slot(var[a], var[b])).collect();
    let Ok(mut pattern) = crate::sparse::FixedPattern::new(dim, col_ptr.clone(), row_idx) else {
        return;
    };
    let mut z: Vec<f64> = est.x.iter().map(|x| x.map_or(0.0, |x| x.z)).collect();
    for pass in 0..2 {
        let t = std::time::Instant::now();
        let mut values = vec![0.0; entries.len()];
        let mut rhs = vec![0.0; dim];
        for (&(a, b, dz, sigma, bearing), &ab) in terms.iter().zip(&slots) {
            // the first pass unweighted: the start's heights are no measure of a bearing
            let res = (z[b] - z[a] - dz) / sigma;
            let w = if bearing && pass > 0 { cfg.robust.weight(res.abs(), cfg.robust_delta) } else { 1.0 }
                / (sigma * sigma);
            // the residual z_b − z_a − dz: a held end's height goes to the right-hand side
            let (va, vb) = (var[a], var[b]);
            let held = |v: usize, i: usize| if v == usize::MAX { z[i] } else { 0.0 };
            if va != usize::MAX {
                values[col_ptr[va]] += w;
                rhs[va] += w * (held(vb, b) - dz);
            }
            if vb != usize::MAX {
                values[col_ptr[vb]] += w;
                rhs[vb] += w * (held(va, a) + dz);
            }
            if ab != usize::MAX {
                values[ab] -= w;
            }
        }
        // a vanishing pull to the start's heights: a node the terms leave floating stays put
        for i in 0..n {
            if var[i] != usize::MAX {
                values[col_ptr[var[i]]] += 1e-9;
                rhs[var[i]] += 1e-9 * z[i];
            }
        }
        if pattern.factor(&values).is_err() {
            tracing::warn!("heights from the elevations: the system is singular; the start's heights are kept");
            return;
        }
        let sol = pattern.solve_refined(&rhs);
        tracing::debug!(ms = ms_since(t), "heights pass");
        for i in 0..n {
            if var[i] != usize::MAX && sol[var[i]].is_finite() {
                z[i] = sol[var[i]];
            }
        }
    }
    for i in 0..n {
        if let (Some(x), true) = (est.x[i].as_mut(), var[i] != usize::MAX) {
            x.z = z[i];
        }
    }
}

/// Node `i`'s world yaw from its own bearings of placed peers (`None` without any).
fn wahba_yaw(bearings: &[Obs], own: &[usize], leveling: &[Mat3], est: &Estimate, i: usize) -> Option<f64> {
    let xi = est.x[i]?;
    let pairs: Vec<BearingPair> = own
        .iter()
        .filter_map(|&k| {
            let b = &bearings[k];
            let d = est.x[b.j]? - xi;
            let dn = d.norm();
            (dn > 1e-6).then(|| BearingPair {
                u_body: b.u_body,
                d_world: d / dn,
                weight: 1.0 / (b.std_rad * b.std_rad),
            })
        })
        .collect();
    wahba(&pairs, Some(&leveling[i])).map(|r| yaw_of(&r, &leveling[i]))
}

/// The yaw of a rotation `Rz(yaw)·leveling`.
fn yaw_of(r: &Mat3, leveling: &Mat3) -> f64 {
    let m = r * leveling.transpose();
    m[(1, 0)].atan2(m[(0, 0)])
}

/// Moves each grown component onto its anchors; returns which components are anchored
/// (two or more hard anchors placed: held from now on).
fn anchor_gauge(net: &Network, comp: &[usize], ncomp: usize, est: &mut Estimate) -> Vec<bool> {
    let mut pairs: Vec<(Vec<Vec3>, Vec<Vec3>)> = vec![(Vec::new(), Vec::new()); ncomp];
    let mut hard: Vec<Vec<usize>> = vec![Vec::new(); ncomp];
    // in node order (the map's order varies between processes, and so would Kabsch's sums)
    let mut anchors: Vec<(&usize, &crate::network::Anchor)> = net.anchors.iter().collect();
    anchors.sort_by_key(|(&i, _)| i);
    for (&i, a) in anchors {
        if comp[i] == usize::MAX || a.std_m > 0.0 {
            continue;
        }
        if let Some(x) = est.x[i] {
            pairs[comp[i]].0.push(x);
            pairs[comp[i]].1.push(a.position);
            hard[comp[i]].push(i);
        }
    }
    let motion: Vec<Option<crate::geometry::RigidMotion>> =
        pairs.iter().map(|(from, to)| (from.len() >= 2).then(|| kabsch(from, to, None, true))).collect();
    for i in 0..net.node_count() {
        let c = comp[i];
        if c == usize::MAX {
            continue;
        }
        let Some(m) = &motion[c] else { continue };
        if let Some(x) = est.x[i] {
            est.x[i] = Some(m.apply(&x));
        }
        let dyaw = m.rotation[(1, 0)].atan2(m.rotation[(0, 0)]);
        if let Some(y) = est.yaw[i] {
            est.yaw[i] = Some(crate::geometry::wrap_angle(y + dyaw));
        }
    }
    // the gauge of the others: their first placed node (and its yaw, when it has one)
    let mut held = vec![false; ncomp];
    for i in 0..net.node_count() {
        est.hold_x[i] = false;
        est.hold_yaw[i] = false;
        let c = comp[i];
        if c != usize::MAX && motion[c].is_none() && !held[c] && est.x[i].is_some() && est.yaw[i].is_some() {
            est.hold_x[i] = true;
            est.hold_yaw[i] = true;
            held[c] = true;
        }
    }
    for i in 0..net.node_count() {
        let c = comp[i];
        if c != usize::MAX && motion[c].is_none() && !held[c] && est.x[i].is_some() {
            est.hold_x[i] = true;
            held[c] = true;
        }
    }
    for (c, hs) in hard.iter().enumerate() {
        if motion[c].is_some() {
            for &i in hs {
                est.x[i] = Some(net.anchors[&i].position);
                est.hold_x[i] = true;
            }
        }
    }
    motion.iter().map(Option::is_some).collect()
}

/// No variable (a held or unoriented node), in a [`Term`].
const NO_VAR: u32 = u32::MAX;

/// One residual term of a refinement with what its block needs: the ranks of its nodes (see
/// `refine`), their variables ([`NO_VAR`] where held) and the measurement.
#[derive(Clone, Copy)]
enum Term {
    Range {
        a: u32,
        b: u32,
        xa: u32,
        xb: u32,
        range: f64,
        std: f64,
        one_sided: Option<f64>,
    },
    /// `u_level`: the body-frame direction levelled by the observer's roll and pitch
    Angle {
        i: u32,
        j: u32,
        xi: u32,
        xj: u32,
        yi: u32,
        u_level: Vec3,
        range: f64,
        std_rad: f64,
        delta: f64,
    },
}

impl Term {
    /// The whitened residual block at positions `x` and yaws `yaw` (both in rank order).
    fn block(&self, x: &[Vec3], yaw: &[f64], range_delta: f64, angle_scale: f64) -> Block {
        let mut cols = Cols::new();
        // a node's three position columns, each scaled by `c(k)`
        let mut position = |v: u32, c: &dyn Fn(usize) -> [f64; 3]| {
            if v != NO_VAR {
                for k in 0..3 {
                    cols.push((v as usize + k, c(k)));
                }
            }
        };
        match *self {
            Term::Range { a, b, xa, xb, range, std, one_sided } => {
                let d = x[b as usize] - x[a as usize];
                let dn = d.norm().max(1e-9);
                let u = d / (dn * std);
                position(xb, &|k| [u[k], 0.0, 0.0]);
                position(xa, &|k| [-u[k], 0.0, 0.0]);
                Block { rows: 1, e: [(dn - range) / std, 0.0, 0.0], one_sided, delta: range_delta, cols }
            }
            Term::Angle { i, j, xi, xj, yi, u_level, range, std_rad, delta } => {
                let s = angle_scale / (range * std_rad).max(1e-3);
                let d = x[j as usize] - x[i as usize];
                let m = range * (rot_z(yaw[i as usize]) * u_level);
                let e = (d - m) * s;
                let unit = |k: usize, sign: f64| {
                    let mut c = [0.0; 3];
                    c[k] = sign * s;
                    c
                };
                position(xj, &|k| unit(k, 1.0));
                position(xi, &|k| unit(k, -1.0));
                if yi != NO_VAR {
                    // ∂(−m)/∂ψ = −ẑ × m
                    cols.push((yi as usize, [m.y * s, -m.x * s, 0.0]));
                }
                Block { rows: 3, e: [e.x, e.y, e.z], one_sided: None, delta, cols }
            }
        }
    }
}

/// Per node, its place along a Z-order (Morton) curve of its horizontal position in the
/// bounding box of the placed nodes (unplaced nodes last).
fn z_order_keys(x: &[Option<Vec3>]) -> Vec<u64> {
    let (mut lo, mut hi) = (Vec3::repeat(f64::INFINITY), Vec3::repeat(f64::NEG_INFINITY));
    for p in x.iter().flatten() {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let span = (hi - lo).xy().max().max(1e-9);
    // spreads the 16 bits of v over the even bits of a u32
    let spread = |v: u32| {
        let mut v = v & 0xffff;
        v = (v | (v << 8)) & 0x00ff_00ff;
        v = (v | (v << 4)) & 0x0f0f_0f0f;
        v = (v | (v << 2)) & 0x3333_3333;
        (v | (v << 1)) & 0x5555_5555
    };
    x.iter()
        .map(|p| match p {
            Some(p) => {
                let q = |c: f64| (((c / span).clamp(0.0, 1.0)) * 65535.0) as u32;
                let d = p - lo;
                u64::from(spread(q(d.x)) | (spread(q(d.y)) << 1))
            }
            None => u64::MAX,
        })
        .collect()
}

/// One residual block: weight, residual vector (1 or 3 rows), and per variable its column(s).
struct Block {
    rows: usize,
    e: [f64; 3],
    /// A range's one-sided NLOS threshold ([`crate::robust::RobustKernel::range`]).
    one_sided: Option<f64>,
    /// The robust kernel's threshold (σ): `robust_delta` for ranges, [`Obs::delta`] for bearings.
    delta: f64,
    /// (variable index, column over the rows)
    cols: Cols,
}

/// A residual block's columns, stored inline: a block touches at most two nodes' positions and
/// one yaw (7 columns), and half a million heap allocations per evaluation — scattered over the
/// heap, so that the assembly chased a pointer per block — cost more than the arithmetic.
#[derive(Clone, Copy)]
struct Cols {
    len: usize,
    items: [(usize, [f64; 3]); 7],
}

impl Cols {
    fn new() -> Self {
        Self { len: 0, items: [(0, [0.0; 3]); 7] }
    }

    fn push(&mut self, c: (usize, [f64; 3])) {
        self.items[self.len] = c;
        self.len += 1;
    }
}

impl std::ops::Deref for Cols {
    type Target = [(usize, [f64; 3])];

    fn deref(&self) -> &Self::Target {
        &self.items[..self.len]
    }
}

/// Each node's 1σ position uncertainty `√tr Σᵢᵢ` from the factor the refinement left in
/// `analysis` (`position_vars`: each node's first position variable, `usize::MAX` for none), in
/// networks up to `uncertainty_max_nodes`.
fn position_std(cfg: &SolverConfig, analysis: &Analysis, position_vars: &[usize]) -> Option<Vec<Option<f64>>> {
    if position_vars.is_empty() || position_vars.len() > cfg.large.uncertainty_max_nodes {
        return None;
    }
    let d = analysis.pattern.as_ref()?.inverse_diagonal()?;
    Some(
        position_vars
            .iter()
            .map(|&v| (v != usize::MAX && v + 2 < d.len()).then(|| (d[v] + d[v + 1] + d[v + 2]).max(0.0).sqrt()))
            .collect(),
    )
}

/// What one refinement may do (see [`refine`]).
struct Pass {
    max_iterations: usize,
    /// move nodes stuck in a wrong basin to their best local candidate, once settled
    relocation: bool,
    /// re-solve groups far costlier than the rest (`[large] repair_basins`)
    repair: bool,
    /// a cold start's map, which settles slowly (the step rules of `[large]`)
    cold: bool,
    /// the deadline and the budget it came from (s): see `[large] time_budget_s`
    budget: Option<(std::time::Instant, f64)>,
}

/// Step 3 (module docs). Returns iterations, (initial, final) cost, each node's first
/// position variable in the last factorised system (`usize::MAX` for a node without), and how
/// it ended.
fn refine(
    net: &Network,
    cfg: &SolverConfig,
    Pass { max_iterations, relocation, repair, cold, budget }: Pass,
    (bearings, leveling): (&[Obs], &[Mat3]),
    est: &mut Estimate,
    obs: &mut dyn StageObserver,
    analysis: &mut Analysis,
) -> (usize, (f64, f64), Vec<usize>, Option<RefinementEnd>) {
    let n = net.node_count();
    // variables: 3 per free placed node, 1 per free oriented placed node with own bearings (with
    // or without in a sequence's solves, see [`Analysis`]); a node's variables are contiguous:
    // x, y, z, yaw — the system is built in node blocks
    let mut xv = vec![usize::MAX; n];
    let mut yv = vec![usize::MAX; n];
    let mut dim = 0;
    let mut has_own = vec![false; n];
    for b in bearings {
        if est.x[b.j].is_some() {
            has_own[b.i] = true;
        }
    }
    // the variables' node order (see [`Analysis`])
    let mut order: Vec<usize> = (0..n).collect();
    if analysis.by_id {
        order.sort_by(|&a, &b| net.ids[a].cmp(&net.ids[b]));
    } else {
        // along a Z-order curve of the start: a node's peers are near it in the variables, the
        // Hessian's blocks and the residual blocks, which keeps the assembly in cache
        let keys = z_order_keys(&est.x);
        order.sort_by_key(|&i| (keys[i], i));
    }
    let mut node_rank = vec![0usize; n];
    for (r, &i) in order.iter().enumerate() {
        node_rank[i] = r;
    }
    for &i in &order {
        if est.x[i].is_some() && !est.hold_x[i] {
            xv[i] = dim;
            dim += 3;
        }
        if est.x[i].is_some() && est.yaw[i].is_some() && (has_own[i] || analysis.by_id) && !est.hold_yaw[i] {
            yv[i] = dim;
            dim += 1;
        }
    }
    if dim == 0 {
        return (0, (0.0, 0.0), Vec::new(), None);
    }
    let ranges: Vec<&crate::network::Edge> =
        net.edges.iter().filter(|e| est.x[e.a].is_some() && est.x[e.b].is_some()).collect();
    let angles: Vec<&Obs> =
        bearings.iter().filter(|b| est.x[b.i].is_some() && est.x[b.j].is_some() && est.yaw[b.i].is_some()).collect();
    // the residual blocks in the order of their pair of nodes (ranks), a pair's range and
    // bearings side by side, each with what its block needs (read in order, not looked up)
    let terms: Vec<Term> = {
        let var = |v: usize| if v == usize::MAX { NO_VAR } else { v as u32 };
        // (lower rank, higher rank, source index): a pair's terms together, ranges first
        let key = |a: usize, b: usize, k: usize| (a.min(b), a.max(b), k);
        let mut keyed: Vec<((usize, usize, usize), Term)> = ranges
            .iter()
            .enumerate()
            .map(|(k, e)| {
                let (a, b) = (node_rank[e.a], node_rank[e.b]);
                let term = Term::Range {
                    a: a as u32,
                    b: b as u32,
                    xa: var(xv[e.a]),
                    xb: var(xv[e.b]),
                    range: e.range_m,
                    std: e.range_std_m,
                    one_sided: cfg.one_sided(e),
                };
                (key(a, b, k), term)
            })
            .chain(angles.iter().enumerate().map(|(k, o)| {
                let (i, j) = (node_rank[o.i], node_rank[o.j]);
                let term = Term::Angle {
                    i: i as u32,
                    j: j as u32,
                    xi: var(xv[o.i]),
                    xj: var(xv[o.j]),
                    yi: var(yv[o.i]),
                    u_level: leveling[o.i] * o.u_body,
                    range: o.range,
                    std_rad: o.std_rad,
                    delta: o.delta,
                };
                (key(i, j, ranges.len() + k), term)
            }))
            .collect();
        keyed.sort_unstable_by_key(|&(key, _)| key);
        keyed.into_iter().map(|(_, term)| term).collect()
    };
    let kernel = cfg.robust;
    let angle_scale = cfg.angle_weight.sqrt();
    // residual blocks at the current estimate (whitened, before the kernel), written over
    // `out`'s: at 10⁵ nodes they take ~150 MB, which a fresh vector would fault in page by
    // page at every evaluation
    let blocks_into = |out: &mut Vec<Block>, x: &[Option<Vec3>], yaw: &[Option<f64>]| {
        // positions and yaws in rank order, next to each other as the terms read them
        let xr: Vec<Vec3> = order.iter().map(|&i| x[i].unwrap_or_default()).collect();
        let yr: Vec<f64> = order.iter().map(|&i| yaw[i].unwrap_or_default()).collect();
        let block = |t: &Term| t.block(&xr, &yr, cfg.robust_delta, angle_scale);
        if out.len() == terms.len() {
            out.par_iter_mut().zip(terms.par_iter()).for_each(|(b, t)| *b = block(t));
        } else {
            *out = terms.par_iter().map(block).collect();
        }
    };
    let norm = |b: &Block| (0..b.rows).map(|r| b.e[r] * b.e[r]).sum::<f64>().sqrt();
    // (cost, weight) of a block: a range keeps its sign (the one-sided NLOS cost)
    let robust = |b: &Block| {
        if b.rows == 1 {
            kernel.range(b.e[0], b.delta, b.one_sided)
        } else {
            let s = norm(b);
            (kernel.cost(s, b.delta), kernel.weight(s, b.delta))
        }
    };
    // summed in block order (not in Rayon's split order), so a run is reproducible bit for bit
    let cost = |bs: &[Block]| bs.par_iter().map(|b| robust(b).0).collect::<Vec<f64>>().iter().sum::<f64>();
    let mut bs = Vec::new();
    blocks_into(&mut bs, &est.x, &est.yaw);
    // the trial step's blocks (swapped with `bs` when the step is accepted)
    let mut trial: Vec<Block> = Vec::new();
    // the damped normal equations' values (reused)
    let mut damped: Vec<f64> = Vec::new();
    let mut current = cost(&bs);
    let initial = current;
    let t_sys = std::time::Instant::now();
    let mut system = match NodeSystem::new(&order, dim, &xv, &yv, &bs, analysis.pattern.take()) {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!(error = %e, "normal equations could not be analysed: the start is not refined");
            return (0, (current, current), Vec::new(), None);
        }
    };
    if system.reused {
        analysis.reused += 1;
    } else {
        analysis.analysed += 1;
    }
    tracing::debug!(
        ms = t_sys.elapsed().as_millis() as u64,
        entries = system.pattern.len(),
        factor_entries = system.pattern.factor_len(),
        "normal equations analysed"
    );
    let mut lambda = 1e-4;
    let mut last_gain = 1.0;
    // a cold start's map settles slowly (module docs, step 4): its (step tolerance, relocation
    // step); a warm one starts settled, and there the median step only follows the gauge's
    // flat modes (a map held by one node turns about it), so it stops on the cost alone
    let settle = cold.then_some((cfg.large.step_tolerance_m, cfg.large.relocation_step_m));
    let mut last_median_step = f64::INFINITY;
    let mut it = 0;
    let mut relocated = false;
    let mut converged = false;
    let (mut max_iterations, mut end_repairs) = (max_iterations, 0);
    // suspects (or gross residuals' seeds) whose group a basin repair tried without gain
    let mut failed = vec![0u8; n];
    // the repairs after convergence cost global iterations: only where those are cheap
    let end_passes = if n <= cfg.large.repair_passes_max_nodes { cfg.large.repair_passes } else { 0 };
    // the passes' time is [`Stage::Search`]'s
    let mut searching = false;
    let mut end = RefinementEnd::Stalled;
    // the last iteration's time (relocation and repairs included): what the next is expected to take
    let mut last_iteration = std::time::Duration::ZERO;
    while it < max_iterations {
        // once the large errors are gone (or halfway): nodes stuck in a wrong basin (a mirror
        // position, a bad multilateration) move to their best local candidate, then on
        let settled_for_relocation = settle.is_none_or(|(_, relocation_step)| last_median_step < relocation_step);
        let mut relocate_now =
            !relocated && ((last_gain < 0.05 && settled_for_relocation) || it + 1 > max_iterations / 2);
        if let Some((deadline, budget_s)) = budget {
            let now = std::time::Instant::now();
            if now + last_iteration > deadline {
                end = RefinementEnd::TimeBudget { iterations: it, budget_s };
                break;
            }
            // the relocation and its repair cost about one more iteration (0.6 s at 10⁵ nodes),
            // and the nodes they move need a few iterations to settle (100k / 15 under a 10 s
            // wall: one iteration after them 0.80 m median, one without them 0.68 m): they run
            // only where the budget leaves time for three iterations after them
            if relocate_now && now + 4 * last_iteration > deadline {
                relocate_now = false;
            }
        }
        let t_loop = std::time::Instant::now();
        it += 1;
        if relocate_now {
            relocated = true;
            let relocated_nodes = if relocation { relocate(cfg, &ranges, &angles, leveling, est) } else { 0 };
            let moved_groups =
                if repair { repair_pass(net, cfg, (bearings, leveling), est, &mut failed, false) } else { 0 };
            if relocated_nodes + moved_groups > 0 {
                blocks_into(&mut bs, &est.x, &est.yaw);
                current = cost(&bs);
                lambda = 1e-4;
            }
        }
        let t_it = std::time::Instant::now();
        let (g, diag) = system.assemble(&bs, |b| robust(b).1);
        let mut clock = IterationClock { assemble_ms: ms_since(t_it), ..Default::default() };
        // Levenberg–Marquardt: retry with more damping until the cost goes down; in the tail
        // (the last iteration gained under 1 %) one retry, then the refinement ends rather
        // than buying factorisations (0.8 s each at 10⁵ nodes) for a vanishing gain
        let mut accepted = false;
        let neg_g: Vec<f64> = g.iter().map(|v| -v).collect();
        let retries = if last_gain < 1e-2 { 2 } else { 8 };
        // the damping's floor: a variable with next to no curvature is damped as one with
        // `damping_floor` of the mean's
        let floor = if cfg.large.damping_floor > 0.0 {
            cfg.large.damping_floor * diag.iter().sum::<f64>() / diag.len().max(1) as f64
        } else {
            1e-9
        };
        for _ in 0..retries {
            damped.clear();
            damped.extend_from_slice(&system.values);
            for (k, &d) in diag.iter().enumerate() {
                damped[system.diagonal[k]] += lambda * d.max(floor) + 1e-12;
            }
            let t = std::time::Instant::now();
            let factored = system.pattern.factor(&damped);
            clock.factor_ms += ms_since(t);
            if factored.is_err() {
                lambda *= 10.0;
                continue;
            }
            let t = std::time::Instant::now();
            let step = system.pattern.solve(&neg_g);
            clock.solve_ms += ms_since(t);
            let t = std::time::Instant::now();
            let mut x = est.x.clone();
            let mut yaw = est.yaw.clone();
            for i in 0..n {
                if xv[i] != usize::MAX {
                    if let Some(p) = x[i].as_mut() {
                        *p += Vec3::new(step[xv[i]], step[xv[i] + 1], step[xv[i] + 2]);
                    }
                }
                if yv[i] != usize::MAX {
                    if let Some(y) = yaw[i].as_mut() {
                        *y = crate::geometry::wrap_angle(*y + step[yv[i]]);
                    }
                }
            }
            blocks_into(&mut trial, &x, &yaw);
            let c = cost(&trial);
            clock.evaluate_ms += ms_since(t);
            clock.tries += 1;
            if c < current {
                let gain = (current - c) / current.max(1e-300);
                last_gain = gain;
                est.x = x;
                est.yaw = yaw;
                std::mem::swap(&mut bs, &mut trial);
                current = c;
                lambda = (lambda * 0.3).max(1e-9);
                accepted = true;
                obs.step("refinement iteration", it, max_iterations, Some(current));
                tracing::debug!(
                    it,
                    cost = current,
                    ms = ms_since(t_it),
                    assemble_ms = clock.assemble_ms,
                    factor_ms = clock.factor_ms,
                    solve_ms = clock.solve_ms,
                    evaluate_ms = clock.evaluate_ms,
                    tries = clock.tries,
                    lambda,
                    "refinement iteration"
                );
                // (the step sizes take a sort of the nodes: only where they are used)
                if settle.is_some() || it == max_iterations || tracing::enabled!(tracing::Level::DEBUG) {
                    let moved = StepSizes::of(&step, &xv);
                    tracing::debug!(
                        it,
                        p50_m = moved.p50,
                        p90_m = moved.p90,
                        max_m = moved.max,
                        over_1m = moved.over_1m,
                        "refinement step"
                    );
                    last_median_step = moved.p50;
                }
                // converged once the cost barely falls *and* (cold) the map has stopped moving:
                // a long-wavelength distortion (a bend across the map) lowers the cost little
                // per iteration while every node still moves tens of centimetres
                converged = gain < cfg.large.relative_tolerance
                    && settle.is_none_or(|(step_tolerance, _)| last_median_step < step_tolerance);
                break;
            }
            tracing::debug!(it, tried = c, current, lambda, "refinement try failed");
            lambda *= 10.0;
        }
        last_iteration = t_loop.elapsed();
        if !accepted || converged || it == max_iterations {
            end = if !accepted {
                RefinementEnd::Stalled
            } else if converged {
                RefinementEnd::Converged
            } else {
                RefinementEnd::IterationCap { iterations: it, median_step_m: last_median_step }
            };
            // converged (or out of iterations): one more basin repair, and a few iterations
            // after it if it moved some
            let pass_left = repair && end_repairs < end_passes;
            if pass_left && !searching {
                searching = true;
                obs.enter(Stage::Search);
            }
            if pass_left && repair_pass(net, cfg, (bearings, leveling), est, &mut failed, cfg.large.repair_search) > 0 {
                end_repairs += 1;
                blocks_into(&mut bs, &est.x, &est.yaw);
                current = cost(&bs);
                lambda = 1e-4;
                converged = false;
                max_iterations = max_iterations.max(it + cfg.large.repair_iterations);
                continue;
            }
            break;
        }
    }
    if searching {
        obs.leave(Stage::Search);
    }
    analysis.pattern = Some(system.pattern);
    (it, (initial, current), xv, Some(end))
}

/// Where one refinement iteration's time went (debug log: `RUST_LOG=swarmloc::large=debug`).
#[derive(Default)]
struct IterationClock {
    assemble_ms: f64,
    /// summed over the damping retries, as are the others below
    factor_ms: f64,
    solve_ms: f64,
    /// the trial's residual blocks and cost
    evaluate_ms: f64,
    tries: usize,
}

fn ms_since(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// How far an accepted step moved the nodes (the stopping rule's median, and the debug log):
/// slow convergence of a coherent, map-wide motion (many nodes moving about as far) looks
/// different from a few nodes settling.
struct StepSizes {
    p50: f64,
    p90: f64,
    max: f64,
    over_1m: usize,
}

impl StepSizes {
    fn of(step: &[f64], xv: &[usize]) -> Self {
        let moved = crate::solver::node_motions(step, xv);
        let at = |q: f64| moved.get(((moved.len().saturating_sub(1)) as f64 * q) as usize).copied().unwrap_or(0.0);
        Self { p50: at(0.5), p90: at(0.9), max: at(1.0), over_1m: moved.iter().filter(|&&m| m > 1.0).count() }
    }
}

/// The refinement's normal equations in node blocks: the Hessian accumulates into one dense
/// 4×4 block per node and one per pair of nodes that share a residual (in a flat buffer), which
/// is gathered into a sparse lower triangle whose pattern — and symbolic analysis — is fixed for
/// the whole refinement (the residual blocks keep their structure from one iteration to the next).
struct NodeSystem {
    /// node and slot (0–2 position, 3 yaw) of each variable
    var_of: Vec<(usize, usize)>,
    /// per node, its place in the variable order
    rank: Vec<usize>,
    /// per residual block, the index of its pair of nodes (`usize::MAX` when it touches one)
    pair_of: Vec<usize>,
    n: usize,
    pairs: usize,
    /// per stored entry of the lower triangle, its source in the flat block buffer
    gather: Vec<usize>,
    /// per entry some residual touches that the pattern lacks (see [`Analysis`]): its source in
    /// the flat block buffer and the diagonal entries of its row and column, which take its
    /// magnitude instead (the matrix factorised then dominates the true one: still positive
    /// definite, and its step a descent direction)
    dropped: Vec<(usize, usize, usize)>,
    /// per variable, its diagonal entry among the stored ones
    diagonal: Vec<usize>,
    pattern: crate::sparse::FixedPattern,
    /// the pattern is the previous refinement's (see [`Analysis`])
    reused: bool,
    /// the node and pair blocks, reused from one assembly to the next (tens of megabytes at
    /// 10⁵ nodes, which a fresh allocation would fault in page by page each iteration)
    flat: Vec<f64>,
    /// the Hessian's values (pattern order) of the last assembly
    values: Vec<f64>,
}

impl NodeSystem {
    fn new(
        order: &[usize],
        dim: usize,
        xv: &[usize],
        yv: &[usize],
        bs: &[Block],
        previous: Option<crate::sparse::FixedPattern>,
    ) -> Result<Self, crate::sparse::SparseError> {
        // nodes in variable order: `rank` is each node's place in it
        let n = order.len();
        let mut rank = vec![0; n];
        for (r, &i) in order.iter().enumerate() {
            rank[i] = r;
        }
        let mut var_of = vec![(0, 0); dim];
        for i in 0..n {
            if xv[i] != usize::MAX {
                for k in 0..3 {
                    var_of[xv[i] + k] = (i, k);
                }
            }
            if yv[i] != usize::MAX {
                var_of[yv[i]] = (i, 3);
            }
        }
        let mut index: std::collections::HashMap<(usize, usize), usize> = std::collections::HashMap::new();
        let mut neighbours: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n];
        // a block's pair of nodes repeats the last block's in the refinement's order (blocks
        // sorted by pair): only a new pair is looked up
        let mut last: Option<((usize, usize), usize)> = None;
        let pair_of: Vec<usize> = bs
            .iter()
            .map(|b| {
                let a = b.cols.first().map_or(usize::MAX, |c| var_of[c.0].0);
                let Some(o) = b.cols.iter().map(|c| var_of[c.0].0).find(|&o| o != a) else { return usize::MAX };
                let key = if rank[a] < rank[o] { (a, o) } else { (o, a) };
                if let Some((_, at)) = last.filter(|(k, _)| *k == key) {
                    return at;
                }
                let next = index.len();
                let at = *index.entry(key).or_insert_with(|| {
                    neighbours[key.0].push((key.1, next));
                    next
                });
                last = Some((key, at));
                at
            })
            .collect();
        let pairs = index.len();
        // which entries of each pair block some residual touches (a yaw meets only the peers
        // it bears on, never another yaw): storing only those keeps the yaws cheap to eliminate
        let mut used = vec![0u16; pairs];
        for (b, &pair) in bs.iter().zip(&pair_of) {
            if pair == usize::MAX {
                continue;
            }
            for &(vp, _) in b.cols.iter() {
                for &(vq, _) in b.cols.iter() {
                    let ((np, kp), (nq, kq)) = (var_of[vp], var_of[vq]);
                    if rank[np] < rank[nq] {
                        used[pair] |= 1 << (4 * kp + kq);
                    }
                }
            }
        }
        // each node's (slot, variable) pairs, in variable order
        let slots: Vec<Vec<(usize, usize)>> = (0..n)
            .map(|i| {
                let mut v = Vec::with_capacity(4);
                if xv[i] != usize::MAX {
                    v.extend((0..3).map(|k| (k, xv[i] + k)));
                }
                if yv[i] != usize::MAX {
                    v.push((3, yv[i]));
                }
                v
            })
            .collect();
        let mut col_ptr = Vec::with_capacity(dim + 1);
        let mut row_idx = Vec::new();
        let mut gather = Vec::new();
        let mut diagonal = vec![0; dim];
        col_ptr.push(0);
        for &a in order {
            let own = &slots[a];
            if own.is_empty() {
                continue;
            }
            neighbours[a].sort_unstable_by_key(|&(b, _)| rank[b]);
            for (c, &(ka, va)) in own.iter().enumerate() {
                for &(kb, vb) in &own[c..] {
                    if vb == va {
                        diagonal[va] = row_idx.len();
                    }
                    row_idx.push(vb);
                    gather.push(16 * rank[a] + 4 * ka + kb);
                }
                for &(b, pair) in &neighbours[a] {
                    for &(kb, vb) in &slots[b] {
                        if used[pair] & (1 << (4 * ka + kb)) == 0 {
                            continue;
                        }
                        row_idx.push(vb);
                        gather.push(16 * (n + pair) + 4 * ka + kb);
                    }
                }
                col_ptr.push(row_idx.len());
            }
        }
        let t = std::time::Instant::now();
        let fresh = |col_ptr, row_idx| {
            let p = crate::sparse::FixedPattern::new(dim, col_ptr, row_idx);
            tracing::debug!(ms = ms_since(t), "ordering and symbolic factorisation");
            p
        };
        // this system's entries placed in a pattern of `len` entries (`place`: an entry's index
        // there, `usize::MAX` when it lacks it): the gather (entries only the pattern has
        // gather the zero slot), the diagonal, and the entries it lacks (see [`Analysis`])
        let zero = 16 * (n + pairs);
        let place_in = |len: usize, place: &dyn Fn(usize) -> usize| {
            let mut sourced = vec![zero; len];
            let diagonal_there: Vec<usize> = diagonal.iter().map(|&d| place(d)).collect();
            let mut dropped = Vec::new();
            for c in 0..dim {
                for k in col_ptr[c]..col_ptr[c + 1] {
                    match place(k) {
                        usize::MAX => dropped.push((gather[k], diagonal_there[row_idx[k]], diagonal_there[c])),
                        there => sourced[there] = gather[k],
                    }
                }
            }
            (sourced, diagonal_there, dropped)
        };
        let (mut dropped, mut reused) = (Vec::new(), false);
        let pattern = match previous.filter(|p| p.dim() == dim) {
            None => fresh(col_ptr, row_idx)?,
            Some(p) => {
                let merged = crate::sparse::merge_patterns(dim, p.structure(), (&col_ptr, &row_idx));
                let missing = merged.row_idx.len() - p.len();
                if missing as f64 <= ANALYSIS_DROP * row_idx.len() as f64 {
                    let mut in_previous = vec![usize::MAX; merged.row_idx.len()];
                    for (k, &at) in merged.of_a.iter().enumerate() {
                        in_previous[at] = k;
                    }
                    (gather, diagonal, dropped) = place_in(p.len(), &|k| in_previous[merged.of_b[k]]);
                    reused = true;
                    tracing::debug!(
                        ms = ms_since(t),
                        entries = p.len(),
                        missing,
                        "previous symbolic factorisation reused"
                    );
                    p
                } else if merged.row_idx.len() as f64 <= ANALYSIS_SLACK * row_idx.len() as f64 {
                    (gather, diagonal, _) = place_in(merged.row_idx.len(), &|k| merged.of_b[k]);
                    let p = crate::sparse::FixedPattern::new(dim, merged.col_ptr, merged.row_idx)?;
                    tracing::debug!(
                        ms = ms_since(t),
                        "ordering and symbolic factorisation of the union with the previous"
                    );
                    p
                } else {
                    fresh(col_ptr, row_idx)?
                }
            }
        };
        Ok(Self {
            var_of,
            rank,
            pair_of,
            n,
            pairs,
            gather,
            dropped,
            diagonal,
            pattern,
            reused,
            flat: Vec::new(),
            values: Vec::new(),
        })
    }

    /// The Gauss–Newton Hessian (pattern order), gradient and diagonal at `bs` with IRLS weights.
    fn assemble(&mut self, bs: &[Block], weight: impl Fn(&Block) -> f64) -> (Vec<f64>, Vec<f64>) {
        let dim = self.var_of.len();
        // one more slot, always zero: the source of entries only a previous pattern has
        let mut flat = std::mem::take(&mut self.flat);
        flat.clear();
        flat.resize(16 * (self.n + self.pairs) + 1, 0.0);
        let mut g = vec![0.0; dim];
        for (b, &pair) in bs.iter().zip(&self.pair_of) {
            let w = weight(b);
            // each column's node, slot and node rank, looked up once per block (not per entry)
            let mut slot = [(0usize, 0usize, 0usize); 7];
            for (p, &(vp, _)) in b.cols.iter().enumerate() {
                let (np, kp) = self.var_of[vp];
                slot[p] = (np, kp, self.rank[np]);
            }
            for (p, &(vp, cp)) in b.cols.iter().enumerate() {
                g[vp] += w * (0..b.rows).map(|r| cp[r] * b.e[r]).sum::<f64>();
                let (np, kp, rp) = slot[p];
                for (q, &(_, cq)) in b.cols[..=p].iter().enumerate() {
                    let hv = w * (0..b.rows).map(|r| cp[r] * cq[r]).sum::<f64>();
                    let (nq, kq, rq) = slot[q];
                    let at = if np == nq {
                        16 * rp + 4 * kp.min(kq) + kp.max(kq)
                    } else {
                        // pair block: column slot in the lower node, row slot in the higher
                        let (kc, kr) = if rp < rq { (kp, kq) } else { (kq, kp) };
                        16 * (self.n + pair) + 4 * kc + kr
                    };
                    flat[at] += hv;
                }
            }
        }
        let mut values = std::mem::take(&mut self.values);
        values.clear();
        values.extend(self.gather.iter().map(|&k| flat[k]));
        // split as d_r = |v|·s, d_c = |v|/s (d_r·d_c = v² keeps the matrix above the true one),
        // s = √(h_rr/h_cc): each diagonal grows by the same share, |v|/√(h_rr·h_cc)
        let compensation: Vec<(usize, usize, f64, f64)> = self
            .dropped
            .iter()
            .map(|&(source, row, col)| {
                let v = flat[source].abs();
                let s = (values[row].max(1e-300) / values[col].max(1e-300)).sqrt();
                (row, col, v * s, v / s)
            })
            .collect();
        for (row, col, dr, dc) in compensation {
            values[row] += dr;
            values[col] += dc;
        }
        let diag: Vec<f64> = self.diagonal.iter().map(|&k| values[k]).collect();
        self.flat = flat;
        self.values = values;
        (g, diag)
    }
}

/// Each node's share of the robust cost at `est`: half of every range and bearing term it is an
/// end of (the terms of [`refine`], whitened and through the kernel).
fn node_costs(net: &Network, cfg: &SolverConfig, (bearings, leveling): (&[Obs], &[Mat3]), est: &Estimate) -> Vec<f64> {
    let mut c = vec![0.0; net.node_count()];
    for e in &net.edges {
        if let (Some(xa), Some(xb)) = (est.x[e.a], est.x[e.b]) {
            let h = range_cost(cfg, e, xa, xb);
            c[e.a] += h / 2.0;
            c[e.b] += h / 2.0;
        }
    }
    for b in bearings {
        if let (Some(xi), Some(xj), Some(y)) = (est.x[b.i], est.x[b.j], est.yaw[b.i]) {
            let h = bearing_cost(cfg, b, xi, xj, y, &leveling[b.i]);
            c[b.i] += h / 2.0;
            c[b.j] += h / 2.0;
        }
    }
    c
}

/// A range term's robust cost (see [`refine`]).
fn range_cost(cfg: &SolverConfig, e: &crate::network::Edge, xa: Vec3, xb: Vec3) -> f64 {
    let r = ((xb - xa).norm().max(1e-9) - e.range_m) / e.range_std_m;
    cfg.robust.range(r, cfg.robust_delta, cfg.one_sided(e)).0
}

/// A bearing term's robust cost (see [`refine`]).
fn bearing_cost(cfg: &SolverConfig, b: &Obs, xi: Vec3, xj: Vec3, yaw: f64, leveling: &Mat3) -> f64 {
    let s = cfg.angle_weight.sqrt() / (b.range * b.std_rad).max(1e-3);
    let m = b.range * (rot_z(yaw) * leveling * b.u_body);
    cfg.robust.cost(((xj - xi - m) * s).norm(), b.delta)
}

/// The sub-network of a basin repair's group (`members`, sorted): the group, and, as hard
/// anchors with their yaws as known headings, the placed peers around it. Returns it with each
/// of its nodes' index in `net`.
fn group_network(
    net: &Network,
    snapshot: &Estimate,
    (adj, members): (&[Vec<usize>], &[usize]),
) -> (Network, Vec<usize>) {
    let inside = |i: usize| members.binary_search(&i).is_ok();
    let mut sub = Network::default();
    let mut local = std::collections::HashMap::new();
    let add = |sub: &mut Network, local: &mut std::collections::HashMap<usize, usize>, i: usize| -> usize {
        *local.entry(i).or_insert_with(|| {
            sub.ids.push(net.ids[i].clone());
            sub.index.insert(net.ids[i].clone(), sub.ids.len() - 1);
            sub.ids.len() - 1
        })
    };
    for &i in members.iter() {
        add(&mut sub, &mut local, i);
    }
    for &i in members.iter() {
        for &k in &adj[i] {
            let e = &net.edges[k];
            let j = e.other(i);
            if inside(j) && j < i {
                continue; // added from its other end
            }
            let Some(xj) = snapshot.x[j] else { continue };
            let lj = add(&mut sub, &mut local, j);
            if !inside(j) {
                sub.anchors.entry(lj).or_insert(crate::network::Anchor { position: xj, std_m: 0.0 });
                if let Some(y) = snapshot.yaw[j] {
                    sub.heading.insert(lj, y);
                }
            }
            sub.edges.push(crate::network::Edge { a: local[&e.a], b: local[&e.b], ..e.clone() });
        }
    }
    for (&i, &l) in &local {
        if let Some(&a) = net.attitude.get(&i) {
            sub.attitude.insert(l, a);
        }
        if let Some(a) = net.anchors.get(&i) {
            sub.anchors.insert(l, a.clone());
        }
    }
    let global: Vec<usize> = {
        let mut g = vec![0; sub.ids.len()];
        for (&i, &l) in &local {
            g[l] = i;
        }
        g
    };
    (sub, global)
}

/// A basin repair's group solved again by the small-network solver's multi-start on its
/// sub-network ([`group_network`]): the full search, since fewer SMACOF starts (4) or seed
/// clusters (1) lose groups at 10k. Returns the new position and yaw of each member placed.
fn search_group(
    net: &Network,
    sub_cfg: &SolverConfig,
    leveling: &[Mat3],
    snapshot: &Estimate,
    (adj, members): (&[Vec<usize>], &[usize]),
) -> std::collections::HashMap<usize, (Vec3, Option<f64>)> {
    let (sub, global) = group_network(net, snapshot, (adj, members));
    let sol = crate::solver::solve(&sub, sub_cfg, &mut crate::solver::Quiet);
    sol.poses
        .iter()
        .filter(|p| members.binary_search(&global[p.node]).is_ok())
        .map(|p| {
            let i = global[p.node];
            (i, (p.position, p.rotation.map(|r| yaw_of(&r, &leveling[i]))))
        })
        .collect()
}

/// One group of a basin repair, solved on its own sub-network ([`group_network`]: the group,
/// its placed peers held as anchors). Two starts: the group grown inward from them by the
/// propagation ([`grow`]: their bearings, then three ranges), and the group as it is, mirrored
/// through their plane (a fold); each is refined with them held, and the cheaper kept. Returns
/// the new position and yaw of each member placed.
fn solve_group(
    net: &Network,
    sub_cfg: &SolverConfig,
    leveling: &[Mat3],
    snapshot: &Estimate,
    (adj, members): (&[Vec<usize>], &[usize]),
) -> std::collections::HashMap<usize, (Vec3, Option<f64>)> {
    let inside = |i: usize| members.binary_search(&i).is_ok();
    let (sub, global) = group_network(net, snapshot, (adj, members));
    let m = sub.ids.len();
    let sub_bearings = bearing_obs(&sub, sub_cfg);
    let sub_leveling: Vec<Mat3> = (0..m).map(|l| leveling[global[l]]).collect();
    let (comp, ncomp) = components(&sub);
    let clusters = yaw_clusters(&sub);
    // the boundary as it is; the group placed by `members_at` (None: grown from the
    // boundary), oriented by the propagation, then refined with the boundary held
    let polish = |members_at: &dyn Fn(usize) -> Option<Vec3>| {
        let start: StartPoses = (
            (0..m).map(|l| if inside(global[l]) { members_at(global[l]) } else { snapshot.x[global[l]] }).collect(),
            (0..m)
                .map(|l| {
                    let i = global[l];
                    (!inside(i)).then(|| snapshot.yaw[i].map(|y| rot_z(y) * leveling[i])).flatten()
                })
                .collect(),
        );
        let mut e = grow(&sub, &clusters, &sub_bearings, &sub_leveling, &comp, ncomp, Some(start));
        anchor_gauge(&sub, &comp, ncomp, &mut e);
        for l in 0..m {
            if !inside(global[l]) {
                e.hold_x[l] = true;
                e.hold_yaw[l] = true;
            }
        }
        let (_, (_, c), ..) = refine(
            &sub,
            sub_cfg,
            // a group within held peers has no map-wide mode to settle: the cost decides
            Pass { max_iterations: 20, relocation: true, repair: false, cold: false, budget: None },
            (&sub_bearings, &sub_leveling),
            &mut e,
            &mut crate::solver::Quiet,
            &mut Analysis::default(),
        );
        (c, e)
    };
    let grown = polish(&|_| None);
    // ...and the group mirrored through the plane of its boundary (a fold)
    let boundary: Vec<Vec3> = (0..m).filter(|&l| !inside(global[l])).filter_map(|l| snapshot.x[global[l]]).collect();
    let centre = boundary.iter().fold(Vec3::zeros(), |a, b| a + b) / boundary.len().max(1) as f64;
    let spread = boundary.iter().fold(Mat3::zeros(), |a, b| a + (b - centre) * (b - centre).transpose());
    let eig = spread.symmetric_eigen();
    let k = (0..3).min_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b])).unwrap_or(2);
    let normal: Vec3 = eig.eigenvectors.column(k).into();
    let mirrored = polish(&|i| snapshot.x[i].map(|x| x - 2.0 * (x - centre).dot(&normal) * normal));
    let best = if mirrored.0 < grown.0 { mirrored.1 } else { grown.1 };
    let mut new_x = std::collections::HashMap::new();
    for l in 0..m {
        let i = global[l];
        if let (true, Some(x)) = (inside(i), best.x[l]) {
            new_x.insert(i, (x, best.yaw[l]));
        }
    }
    new_x
}

/// A node's new position and yaw (index, position, yaw).
type NodeMove = (usize, Vec3, Option<f64>);

/// A group a basin-repair pass tries: its members (sorted), the nodes whose tabu it sets when it
/// fails (its suspects, or a gross residual's seed), and the level it sets them to (1: tried by
/// the two starts, 2: also by the search, 3: a gross residual's group, searched).
struct RepairGroup {
    members: Vec<usize>,
    keys: Vec<usize>,
    level: u8,
}

/// One [`repair_basins`] pass, logged; returns the groups moved.
fn repair_pass(
    net: &Network,
    cfg: &SolverConfig,
    bl: (&[Obs], &[Mat3]),
    est: &mut Estimate,
    failed: &mut [u8],
    search: bool,
) -> usize {
    let t = std::time::Instant::now();
    let (groups, moved) = repair_basins(net, cfg, bl, est, failed, search);
    tracing::debug!(ms = ms_since(t), groups, moved, "basin repair");
    moved
}

/// The basin repair of a cold refinement ([`LargeConfig::repair_basins`]): nodes whose cost is
/// over `repair_cost_factor` times the median node's are grouped over their edges, each group
/// with its placed peers, and each group with `repair_min_suspects` or more is re-solved on its
/// own ([`solve_group`]). A group takes the new poses when its cost (every term touching it)
/// drops by 1 %; groups that overlap are applied one at a time, the largest gain first. A
/// `search` pass (those after convergence, in networks up to `repair_passes_max_nodes`) also
/// tries a group neither start improves by the small-network solver's multi-start. A group
/// whose suspects were all tried before without gain (`failed`: 1 by the starts, 2 also by the
/// search) is not tried again at that level. A search pass then also tries the groups that
/// gross range residuals seed ([`gross_groups`]; `failed` 3 once searched). A member the
/// group's own solve leaves unplaced stays where it is. Returns the groups tried and the
/// groups moved.
fn repair_basins(
    net: &Network,
    cfg: &SolverConfig,
    (bearings, leveling): (&[Obs], &[Mat3]),
    est: &mut Estimate,
    failed: &mut [u8],
    search: bool,
) -> (usize, usize) {
    let n = net.node_count();
    let costs = node_costs(net, cfg, (bearings, leveling), est);
    let mut placed: Vec<f64> = (0..n).filter(|&i| est.x[i].is_some()).map(|i| costs[i]).collect();
    if placed.is_empty() {
        return (0, 0);
    }
    let mid = placed.len() / 2;
    let median = *placed.select_nth_unstable_by(mid, f64::total_cmp).1;
    let adj = net.adjacency();
    let suspect: Vec<bool> = (0..n)
        .map(|i| est.x[i].is_some() && !est.hold_x[i] && costs[i] > cfg.large.repair_cost_factor * median)
        .collect();
    // the suspects grouped over their edges, each group with its placed peers (a peer may
    // border two groups: groups that overlap are applied one at a time, below)
    let mut core_of = vec![usize::MAX; n];
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for s0 in 0..n {
        if !suspect[s0] || core_of[s0] != usize::MAX {
            continue;
        }
        let g = groups.len();
        let mut members = vec![s0];
        core_of[s0] = g;
        let mut at = 0;
        while at < members.len() {
            let i = members[at];
            at += 1;
            for &k in &adj[i] {
                let j = net.edges[k].other(i);
                if suspect[j] && core_of[j] == usize::MAX {
                    core_of[j] = g;
                    members.push(j);
                }
            }
        }
        let core = members.len();
        for c in 0..core {
            for &k in &adj[members[c]] {
                let j = net.edges[k].other(members[c]);
                if est.x[j].is_some() && !est.hold_x[j] && core_of[j] != g && !members.contains(&j) {
                    members.push(j);
                }
            }
        }
        members.sort_unstable();
        groups.push(members);
    }
    if tracing::enabled!(tracing::Level::DEBUG) {
        let mut sizes: Vec<usize> = groups.iter().map(Vec::len).collect();
        sizes.sort_unstable_by(|a, b| b.cmp(a));
        tracing::debug!(
            suspects = suspect.iter().filter(|&&s| s).count(),
            median,
            groups = groups.len(),
            largest = ?&sizes[..sizes.len().min(8)],
            "basin repair: suspects"
        );
    }
    // a suspect or two alone are mostly noise, not a basin; a group whose suspects were all
    // tried before without gain, as far as this pass would try it (1: by the two starts, 2:
    // also by the search), is not tried again
    let level = if search { 2 } else { 1 };
    let mut tried: Vec<RepairGroup> = groups
        .into_iter()
        .filter(|g| {
            let core = || g.iter().filter(|&&i| suspect[i]);
            g.len() <= cfg.large.repair_max_nodes
                && core().count() >= cfg.large.repair_min_suspects
                && !core().all(|&i| failed[i] >= level)
        })
        .map(|g| {
            let keys = g.iter().copied().filter(|&i| suspect[i]).collect();
            RepairGroup { members: g, keys, level }
        })
        .collect();
    if search && cfg.large.repair_gross_sigma > 0.0 {
        tried.extend(gross_groups(net, cfg, &adj, est, failed, &tried));
    }
    let mut bearings_of: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (k, b) in bearings.iter().enumerate() {
        bearings_of[b.i].push(k);
        bearings_of[b.j].push(k);
    }
    // the groups' own refinements: no repair of their own
    // (a group's solve has no budget of its own: the whole refinement's deadline governs)
    let sub_cfg = SolverConfig {
        large: LargeConfig { repair_basins: false, time_budget_s: None, ..cfg.large.clone() },
        ..cfg.clone()
    };
    let snapshot = &*est;
    let mut moves: Vec<(f64, Vec<NodeMove>)> = tried
        .par_iter()
        .filter_map(|RepairGroup { members, keys, .. }| {
            // the group's cost: every term touching it, at positions `x` and yaws `yaw`
            let local_cost = |x: &dyn Fn(usize) -> Option<Vec3>, yaw: &dyn Fn(usize) -> Option<f64>| {
                let mut c = 0.0;
                let mut seen_edges = std::collections::HashSet::new();
                let mut seen_bearings = std::collections::HashSet::new();
                for &i in members.iter() {
                    for &k in &adj[i] {
                        let e = &net.edges[k];
                        if seen_edges.insert(k) {
                            if let (Some(xa), Some(xb)) = (x(e.a), x(e.b)) {
                                c += range_cost(cfg, e, xa, xb);
                            }
                        }
                    }
                    for &k in &bearings_of[i] {
                        let b = &bearings[k];
                        if seen_bearings.insert(k) {
                            if let (Some(xi), Some(xj), Some(y)) = (x(b.i), x(b.j), yaw(b.i)) {
                                c += bearing_cost(cfg, b, xi, xj, y, &leveling[b.i]);
                            }
                        }
                    }
                }
                c
            };
            let before = local_cost(&|i| snapshot.x[i], &|i| snapshot.yaw[i]);
            // a member the group's own solve left unplaced stays where it is
            let cost_of = |new_x: &std::collections::HashMap<usize, (Vec3, Option<f64>)>| {
                if new_x.is_empty() {
                    return f64::INFINITY;
                }
                local_cost(&|i| new_x.get(&i).map(|q| q.0).or(snapshot.x[i]), &|i| {
                    new_x.get(&i).map_or(snapshot.yaw[i], |q| q.1.or(snapshot.yaw[i]))
                })
            };
            let mut new_x = solve_group(net, &sub_cfg, leveling, snapshot, (&adj, &members[..]));
            let mut after = cost_of(&new_x);
            if after >= 0.99 * before && search {
                let t = std::time::Instant::now();
                let searched = search_group(net, &sub_cfg, leveling, snapshot, (&adj, &members[..]));
                let c = cost_of(&searched);
                tracing::debug!(
                    nodes = members.len(),
                    ms = ms_since(t),
                    before,
                    cheap = after,
                    searched = c,
                    "basin repair: search"
                );
                if c < after {
                    (new_x, after) = (searched, c);
                }
            }
            if !after.is_finite() {
                return None;
            }
            let excess: f64 = keys.iter().map(|&i| costs[i] / median).sum();
            if tracing::enabled!(tracing::Level::DEBUG) {
                let ids: Vec<&str> = keys.iter().map(|&i| net.ids[i].as_str()).collect();
                tracing::debug!(
                    nodes = members.len(),
                    suspects = keys.len(),
                    excess,
                    before,
                    after,
                    ?ids,
                    "basin repair: group"
                );
            }
            let mut m: Vec<NodeMove> = new_x.into_iter().map(|(i, (x, y))| (i, x, y)).collect();
            m.sort_unstable_by_key(|q| q.0);
            (after < 0.99 * before).then_some((before - after, m))
        })
        .collect();
    // the largest gains first; a group that shares a node with one already moved waits
    moves.sort_by(|a, b| b.0.total_cmp(&a.0));
    for g in &tried {
        for &i in &g.keys {
            failed[i] = failed[i].max(g.level);
        }
    }
    let mut touched = vec![false; n];
    let mut moved = 0;
    for (_, m) in &moves {
        if m.iter().any(|q| touched[q.0]) {
            continue;
        }
        moved += 1;
        for &(i, x, y) in m {
            touched[i] = true;
            failed[i] = 0;
            est.x[i] = Some(x);
            if y.is_some() {
                est.yaw[i] = y;
            }
        }
    }
    (tried.len(), moved)
}

/// The groups a search pass tries around gross range residuals
/// ([`LargeConfig::repair_gross_sigma`]): each seed (the largest residuals first, not yet
/// searched, in no group already tried) with its free placed peers, grown by every node with
/// three or more edges into the group until none has (a group that reaches
/// `repair_gross_max_nodes` is dropped). A seed searched so is not seeded again (`failed` 3)
/// until its group moves.
fn gross_groups(
    net: &Network,
    cfg: &SolverConfig,
    adj: &[Vec<usize>],
    est: &Estimate,
    failed: &[u8],
    tried: &[RepairGroup],
) -> Vec<RepairGroup> {
    let n = net.node_count();
    let free = |i: usize| est.x[i].is_some() && !est.hold_x[i];
    let mut worst = vec![0.0f64; n];
    for e in net.edges.iter().filter(|e| e.nlos_reports == 0) {
        if let (Some(xa), Some(xb)) = (est.x[e.a], est.x[e.b]) {
            let r = ((xb - xa).norm() - e.range_m).abs() / e.range_std_m.max(1e-9);
            worst[e.a] = worst[e.a].max(r);
            worst[e.b] = worst[e.b].max(r);
        }
    }
    let mut seeds: Vec<usize> =
        (0..n).filter(|&i| free(i) && failed[i] < 3 && worst[i] > cfg.large.repair_gross_sigma).collect();
    seeds.sort_by(|&a, &b| worst[b].total_cmp(&worst[a]).then(a.cmp(&b)));
    let mut covered = vec![false; n];
    for g in tried {
        for &i in &g.members {
            covered[i] = true;
        }
    }
    let cap = cfg.large.repair_gross_max_nodes.max(2);
    let mut out = Vec::new();
    for s in seeds {
        if out.len() >= cfg.large.repair_gross_groups {
            break;
        }
        if covered[s] {
            continue;
        }
        let mut inside = std::collections::HashSet::from([s]);
        let mut members = vec![s];
        for &k in &adj[s] {
            let j = net.edges[k].other(s);
            if free(j) && inside.insert(j) {
                members.push(j);
            }
        }
        while members.len() < cap {
            let mut into: std::collections::BTreeMap<usize, usize> = std::collections::BTreeMap::new();
            for &i in &members {
                for &k in &adj[i] {
                    let j = net.edges[k].other(i);
                    if free(j) && !inside.contains(&j) {
                        *into.entry(j).or_default() += 1;
                    }
                }
            }
            let join: Vec<usize> = into.into_iter().filter(|&(_, c)| c >= 3).map(|(j, _)| j).collect();
            if join.is_empty() {
                break;
            }
            for j in join.into_iter().take(cap - members.len()) {
                inside.insert(j);
                members.push(j);
            }
        }
        for &i in &members {
            covered[i] = true;
        }
        members.sort_unstable();
        tracing::debug!(seed = %net.ids[s], residual_sigma = worst[s], nodes = members.len(), "basin repair: gross group");
        // a group that would not stop growing is no cluster hanging on a few nodes
        if members.len() < cap {
            out.push(RepairGroup { members, keys: vec![s], level: 3 });
        }
    }
    out
}

/// Moves every node whose residuals are far beyond their noise to the best of its local
/// candidates (multilateration from its peers, a placed peer's bearing of it, its mirror image
/// through its peers' plane), judged by the node's own robust cost with its yaw re-fitted.
/// Returns how many moved.
fn relocate(
    cfg: &SolverConfig,
    ranges: &[&crate::network::Edge],
    angles: &[&Obs],
    leveling: &[Mat3],
    est: &mut Estimate,
) -> usize {
    let n = est.x.len();
    let mut range_of: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (k, e) in ranges.iter().enumerate() {
        range_of[e.a].push(k);
        range_of[e.b].push(k);
    }
    let mut own: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut seen: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (k, b) in angles.iter().enumerate() {
        own[b.i].push(k);
        seen[b.j].push(k);
    }
    // node i's cost at position p (yaw re-fitted from its own bearings); (cost, terms, yaw)
    let local = |x: &[Option<Vec3>], yaw: &[Option<f64>], i: usize, p: Vec3| -> (f64, usize, Option<f64>) {
        let mut c = 0.0;
        let mut terms = 0;
        for &k in &range_of[i] {
            let e = ranges[k];
            let Some(q) = x[e.other(i)] else { continue };
            c += cfg.robust.range(((p - q).norm() - e.range_m) / e.range_std_m, cfg.robust_delta, cfg.one_sided(e)).0;
            terms += 1;
        }
        for &k in &seen[i] {
            let b = angles[k];
            let (Some(q), Some(y)) = (x[b.i], yaw[b.i]) else { continue };
            let m = b.range * (rot_z(y) * leveling[b.i] * b.u_body);
            c += cfg.robust.cost(((p - q) - m).norm() / (b.range * b.std_rad).max(1e-3), b.delta);
            terms += 1;
        }
        let pairs: Vec<BearingPair> = own[i]
            .iter()
            .filter_map(|&k| {
                let b = angles[k];
                let d = x[b.j]? - p;
                let dn = d.norm();
                (dn > 1e-6).then(|| BearingPair { u_body: b.u_body, d_world: d / dn, weight: 1.0 })
            })
            .collect();
        let new_yaw = wahba(&pairs, Some(&leveling[i])).map(|r| yaw_of(&r, &leveling[i]));
        if let Some(y) = new_yaw.or(yaw[i]) {
            for &k in &own[i] {
                let b = angles[k];
                let Some(q) = x[b.j] else { continue };
                let m = b.range * (rot_z(y) * leveling[b.i] * b.u_body);
                c += cfg.robust.cost(((q - p) - m).norm() / (b.range * b.std_rad).max(1e-3), b.delta);
                terms += 1;
            }
        }
        (c, terms, new_yaw)
    };
    let snapshot_x = est.x.clone();
    let snapshot_yaw = est.yaw.clone();
    let moves: Vec<(usize, Vec3, Option<f64>)> = (0..n)
        .into_par_iter()
        .filter_map(|i| {
            let p0 = snapshot_x[i]?;
            if est.hold_x[i] {
                return None;
            }
            let (c0, terms, _) = local(&snapshot_x, &snapshot_yaw, i, p0);
            // mean cost per term beyond 3σ-equivalent (Huber cost of 3 is 4.0 at δ = 2)
            if terms == 0 || c0 / (terms as f64) < 4.0 {
                return None;
            }
            let peers: Vec<(Vec3, f64, f64)> = range_of[i]
                .iter()
                .filter_map(|&k| {
                    let e = ranges[k];
                    snapshot_x[e.other(i)].map(|q| (q, e.range_m, e.range_std_m))
                })
                .collect();
            let mut cands: Vec<Vec3> = Vec::new();
            if peers.len() >= 3 {
                cands.push(crate::solver::multilaterate(&peers).0);
                // mirror image through the peers' best-fit plane
                let c = peers.iter().map(|p| p.0).sum::<Vec3>() / peers.len() as f64;
                let mut cov = Mat3::zeros();
                for p in &peers {
                    cov += (p.0 - c) * (p.0 - c).transpose();
                }
                let eig = cov.symmetric_eigen();
                let k = (0..3).min_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b])).unwrap_or(2);
                let nrm = eig.eigenvectors.column(k).into_owned();
                cands.push(p0 - 2.0 * (p0 - c).dot(&nrm) * nrm);
            }
            for &k in &seen[i] {
                let b = angles[k];
                if let (Some(q), Some(y)) = (snapshot_x[b.i], snapshot_yaw[b.i]) {
                    cands.push(q + b.range * (rot_z(y) * leveling[b.i] * b.u_body));
                }
            }
            let mut best: Option<(f64, Vec3, Option<f64>)> = None;
            for p in cands {
                let (c, _, y) = local(&snapshot_x, &snapshot_yaw, i, p);
                if c < 0.5 * c0 && best.as_ref().is_none_or(|b| c < b.0) {
                    best = Some((c, p, y));
                }
            }
            best.map(|(_, p, y)| (i, p, y))
        })
        .collect();
    for &(i, p, y) in &moves {
        est.x[i] = Some(p);
        if y.is_some() && !est.hold_yaw[i] {
            est.yaw[i] = y;
        }
    }
    moves.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The node-block system gathers exactly `Jᵀ W J` and `Jᵀ W e`, and its factor solves it.
    #[test]
    fn node_system_matches_dense_normal_equations() {
        // 4 nodes: 0 and 2 with position and yaw, 1 position only, 3 yaw only (held position)
        let xv = [0, 4, 7, usize::MAX];
        let yv = [3, usize::MAX, 10, 11];
        let dim = 12;
        let mut rng = 7u64;
        let mut r = || {
            rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((rng >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let col = |r: &mut dyn FnMut() -> f64| [r(), r(), r()];
        let mut bs = Vec::new();
        // range-like blocks between position nodes, bearing-like blocks with a yaw column
        for (a, b) in [(0, 1), (1, 2), (0, 2)] {
            let mut cols = Cols::new();
            for k in 0..3 {
                cols.push((xv[b] + k, [r(), 0.0, 0.0]));
                cols.push((xv[a] + k, [r(), 0.0, 0.0]));
            }
            bs.push(Block { rows: 1, e: [r(), 0.0, 0.0], one_sided: None, delta: 2.0, cols });
        }
        for (i, j) in [(0, 1), (2, 0), (3, 1), (3, 2)] {
            let mut cols = Cols::new();
            for k in 0..3 {
                if xv[j] != usize::MAX {
                    cols.push((xv[j] + k, col(&mut r)));
                }
                if xv[i] != usize::MAX {
                    cols.push((xv[i] + k, col(&mut r)));
                }
            }
            cols.push((yv[i], col(&mut r)));
            bs.push(Block { rows: 3, e: [r(), r(), r()], one_sided: None, delta: 2.0, cols });
        }
        let weight = |b: &Block| 1.0 / (1.0 + b.e[0].abs());
        let mut sys = NodeSystem::new(&[0, 1, 2, 3], dim, &xv, &yv, &bs, None).unwrap();
        let (g, diag) = sys.assemble(&bs, weight);
        let values = sys.values.clone();
        let mut h = vec![vec![0.0; dim]; dim];
        let mut gd = vec![0.0; dim];
        for b in &bs {
            let w = weight(b);
            for &(vp, cp) in b.cols.iter() {
                gd[vp] += w * (0..b.rows).map(|r| cp[r] * b.e[r]).sum::<f64>();
                for &(vq, cq) in b.cols.iter() {
                    h[vp][vq] += w * (0..b.rows).map(|r| cp[r] * cq[r]).sum::<f64>();
                }
            }
        }
        for k in 0..dim {
            assert!((g[k] - gd[k]).abs() < 1e-12, "gradient {k}");
            assert!((diag[k] - h[k][k]).abs() < 1e-12, "diagonal {k}");
        }
        // damped so it is positive definite; then solve and compare with the dense product
        let mut damped = values.clone();
        for k in 0..dim {
            damped[sys.diagonal[k]] += 1.0;
            h[k][k] += 1.0;
        }
        sys.pattern.factor(&damped).unwrap();
        let x = sys.pattern.solve_refined(&gd);
        for (p, row) in h.iter().enumerate() {
            let hx: f64 = row.iter().zip(&x).map(|(a, b)| a * b).sum();
            assert!((hx - gd[p]).abs() < 1e-9, "row {p}: {hx} vs {}", gd[p]);
        }
    }

    /// The heights from the elevations, on a city's noisy bearings (3°, NLOS, IMU roll and
    /// pitch with 1° noise) with the true horizontal positions and every height at the start's
    /// one guess: they come within a metre of the truth and the hard anchors keep theirs;
    /// without any usable bearing, the ranges' pull keeps every height within the held ones.
    #[test]
    fn heights_come_from_the_bearings_elevations() {
        let sc = crate::sim::simulate(&crate::scale::city(1000, 6, 4).unwrap()).unwrap();
        let cfg = SolverConfig::default();
        let net = Network::from_records(&sc.records, &cfg.measurement);
        let truth: std::collections::HashMap<&str, Vec3> =
            sc.ids.iter().map(String::as_str).zip(sc.positions.iter().copied()).collect();
        let n = net.node_count();
        let start = |net: &Network| {
            let mut est = Estimate {
                x: (0..n).map(|i| truth.get(net.ids[i].as_str()).map(|p| Vec3::new(p.x, p.y, 15.0))).collect(),
                yaw: vec![None; n],
                hold_x: vec![false; n],
                hold_yaw: vec![false; n],
            };
            for (&i, a) in &net.anchors {
                est.x[i] = Some(a.position);
                est.hold_x[i] = true;
            }
            est
        };
        let error = |est: &Estimate| {
            let mut e: Vec<f64> =
                (0..n).filter_map(|i| Some((est.x[i]?.z - truth.get(net.ids[i].as_str())?.z).abs())).collect();
            e.sort_by(f64::total_cmp);
            (e[e.len() / 2], e[e.len() * 9 / 10])
        };
        let leveling: Vec<Mat3> = (0..n).map(|i| net.leveling(i)).collect();
        let bearings = bearing_obs(&net, &cfg);
        assert!(bearings.len() > n, "{} bearings", bearings.len());
        let mut est = start(&net);
        let before = error(&est);
        level_heights(&net, &cfg, (&bearings, &leveling), &mut est);
        let after = error(&est);
        assert!(before.0 > 5.0, "the start's heights are a guess: {before:?}");
        assert!(after.0 < 1.0 && after.1 < 2.5, "heights off by {after:?} (median, p90), from {before:?}");
        for (&i, a) in &net.anchors {
            assert_eq!(est.x[i], Some(a.position), "anchor {} moved", net.ids[i]);
        }
        // without bearings the ranges only pull peers together: each height becomes a weighted
        // mean of its peers', so none leaves the span of the held ones and the start's guess
        let mut flat = start(&net);
        level_heights(&net, &cfg, (&[], &leveling), &mut flat);
        let held = net.anchors.values().map(|a| a.position.z).chain([15.0]);
        let (lo, hi) = held.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), z| (lo.min(z), hi.max(z)));
        let span = (0..n)
            .filter(|&i| !flat.hold_x[i])
            .filter_map(|i| flat.x[i].map(|x| x.z))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), z| (a.min(z), b.max(z)));
        assert!(span.0 >= lo - 1e-6 && span.1 <= hi + 1e-6, "heights {span:?} outside the held span {lo}..{hi}");
        assert!(span.1 - span.0 > 1.0, "the anchors pull their peers off the guess: {span:?}");
    }

    /// A time budget stops the refinement and says so: with none left, the start's map comes
    /// back unrefined (every node still placed) and the report says `TimeBudget` after no
    /// iteration; with more than enough, the solve is the one without a budget, to the bit.
    #[test]
    fn a_time_budget_stops_the_refinement_and_says_so() {
        let sc = crate::sim::simulate(&crate::scale::city(400, 6, 5).unwrap()).unwrap();
        let run = |budget: Option<f64>| {
            let mut cfg = SolverConfig::default();
            cfg.large.time_budget_s = budget;
            let net = Network::from_records(&sc.records, &cfg.measurement);
            let sol = solve(&net, &cfg, &mut crate::solver::Quiet);
            let main = sol.report.components.iter().max_by_key(|c| c.nodes).unwrap().clone();
            let mut bits: Vec<(String, [u64; 3])> = sol
                .poses
                .iter()
                .map(|p| (net.ids[p.node].clone(), [p.position.x, p.position.y, p.position.z].map(f64::to_bits)))
                .collect();
            bits.sort();
            (main, bits)
        };
        let (free, free_poses) = run(None);
        let (none_left, start_poses) = run(Some(0.0));
        assert_eq!(none_left.refinement, Some(RefinementEnd::TimeBudget { iterations: 0, budget_s: 0.0 }));
        assert_eq!(none_left.lm_iterations, 0);
        assert_eq!(none_left.initial_cost, none_left.final_cost);
        assert!(none_left.final_cost > free.final_cost, "{} vs {}", none_left.final_cost, free.final_cost);
        assert_eq!(start_poses.len(), free_poses.len(), "a node lost to the budget");
        let (ample, ample_poses) = run(Some(1e6));
        assert_eq!(ample.refinement, free.refinement);
        assert!(ample_poses == free_poses, "an unused budget changed the solve");
    }

    /// The same measurements, built into two networks (whose hash maps iterate in different
    /// orders), solve to the same bits: nothing sums in map or thread-scheduling order.
    #[test]
    fn a_solve_is_reproducible_bit_for_bit() {
        let sc = crate::sim::simulate(&crate::scale::city(400, 6, 5).unwrap()).unwrap();
        let cfg = SolverConfig::default();
        let run = || {
            let net = Network::from_records(&sc.records, &cfg.measurement);
            let sol = solve(&net, &cfg, &mut crate::solver::Quiet);
            let mut poses: Vec<(String, [u64; 3])> = sol
                .poses
                .iter()
                .map(|p| {
                    (net.ids[p.node].clone(), [p.position.x.to_bits(), p.position.y.to_bits(), p.position.z.to_bits()])
                })
                .collect();
            poses.sort();
            poses
        };
        let first = run();
        assert!(first.len() > 300, "placed {}", first.len());
        for _ in 0..3 {
            assert!(run() == first, "a second solve of the same measurements differs");
        }
    }

    /// The search after convergence is its own stage inside the refinement, and runs only in
    /// networks up to `repair_passes_max_nodes` (`bench scale` takes it out of the growth ratio).
    #[test]
    fn the_search_after_convergence_is_a_stage_of_the_refinement() {
        #[derive(Default)]
        struct Events(Vec<(bool, Stage)>);
        impl StageObserver for Events {
            fn enter(&mut self, s: Stage) {
                self.0.push((true, s));
            }
            fn leave(&mut self, s: Stage) {
                self.0.push((false, s));
            }
        }
        let sc = crate::sim::simulate(&crate::scale::city(400, 6, 5).unwrap()).unwrap();
        let events = |max_nodes: usize| {
            let mut cfg = SolverConfig::default();
            cfg.large.repair_passes_max_nodes = max_nodes;
            let net = Network::from_records(&sc.records, &cfg.measurement);
            let mut ev = Events::default();
            solve(&net, &cfg, &mut ev);
            ev.0
        };
        let ev = events(20_000);
        let at = |e: (bool, Stage)| ev.iter().position(|&x| x == e).unwrap_or_else(|| panic!("{e:?} in {ev:?}"));
        assert!(at((true, Stage::Refine)) < at((true, Stage::Search)), "{ev:?}");
        assert!(at((true, Stage::Search)) < at((false, Stage::Search)), "{ev:?}");
        assert!(at((false, Stage::Search)) < at((false, Stage::Refine)), "{ev:?}");
        assert_eq!(ev.iter().filter(|e| e.1 == Stage::Search).count(), 2, "{ev:?}");
        assert!(!events(100).iter().any(|e| e.1 == Stage::Search), "a 400-node network over the limit searched");
    }

    /// A leader's rounds (issue 4): the solves of a sequence reuse the first one's analysis
    /// although their network has bearings the first lacked (those entries compensated on the
    /// diagonal: a damped Newton step, with the exact gradient), and, each warm from the last
    /// (as a leader's rounds are), they converge to where a solve with its own analysis and a
    /// tight tolerance ends.
    #[test]
    fn a_sequence_of_solves_reuses_its_analysis_and_converges_as_fresh_solves() {
        let sc = crate::sim::simulate(&crate::scale::city(400, 5, 3).unwrap()).unwrap();
        let cfg = SolverConfig::default();
        let net = Network::from_records(&sc.records, &cfg.measurement);
        let cold = solve(&net, &cfg, &mut crate::solver::Quiet);
        let prior_of = |s: &Solution, off: f64| {
            let mut prior: Vec<Option<PriorPose>> = vec![None; net.node_count()];
            for (k, p) in s.poses.iter().enumerate() {
                let d = Vec3::new((k as f64 * 0.7).sin(), (k as f64 * 1.3).cos(), 0.0) * off;
                prior[p.node] = Some(PriorPose { position: p.position + d, rotation: p.rotation });
            }
            prior
        };
        // the cold map, each node 0.5 m off: the warm solves have work to do
        let prior = prior_of(&cold, 0.5);
        let mut first = net.clone();
        // a few bearings, within the share of entries a reuse may lack (ANALYSIS_DROP)
        let lacking = first.edges.iter_mut().step_by(7).filter_map(|e| e.bearing_ab.take()).take(3).count();
        assert_eq!(lacking, 3);
        let mut analysis = Analysis::for_sequence();
        let mut last = solve_warm_reusing(&first, &cfg, &prior, &mut crate::solver::Quiet, &mut analysis);
        for _ in 0..4 {
            last = solve_warm_reusing(&net, &cfg, &prior_of(&last, 0.0), &mut crate::solver::Quiet, &mut analysis);
        }
        assert_eq!(analysis.counts(), (4, 1), "(reused, analysed)");
        let mut tight = cfg.clone();
        tight.large.relative_tolerance = 1e-7;
        tight.large.warm_iterations = 200;
        let best = solve_warm(&net, &tight, &prior, &mut crate::solver::Quiet);
        let at: std::collections::HashMap<usize, Vec3> = best.poses.iter().map(|p| (p.node, p.position)).collect();
        let apart = |s: &Solution| {
            let mut d: Vec<f64> = s.poses.iter().map(|p| (p.position - at[&p.node]).norm()).collect();
            d.sort_by(f64::total_cmp);
            d[d.len() / 2]
        };
        let own = solve_warm(&net, &cfg, &prior, &mut crate::solver::Quiet);
        assert_eq!(last.poses.len(), best.poses.len());
        assert!(
            apart(&last) <= apart(&own).max(0.01),
            "median {:.4} m from the optimum (own analysis: {:.4} m)",
            apart(&last),
            apart(&own)
        );
    }

    /// A warm solve from a perturbed prior stays in the prior's frame (no anchors: its shift
    /// and turn against the truth are small) and takes the prior's 1 m noise down to the
    /// measurements' (aligned, at least as good as a cold solve's).
    #[test]
    fn warm_start_keeps_the_prior_frame_and_refines() {
        let sc = crate::sim::simulate(&crate::scale::city(400, 0, 3).unwrap()).unwrap();
        let cfg = SolverConfig::default();
        let net = Network::from_records(&sc.records, &cfg.measurement);
        let truth: std::collections::HashMap<&str, usize> =
            sc.ids.iter().enumerate().map(|(k, id)| (id.as_str(), k)).collect();
        let mut rng = 11u64;
        let mut noise = || {
            rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((rng >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let prior: Vec<Option<PriorPose>> = net
            .ids
            .iter()
            .map(|id| {
                let k = truth[id.as_str()];
                Some(PriorPose {
                    position: sc.positions[k] + Vec3::new(noise(), noise(), 0.3 * noise()),
                    rotation: Some(sc.rotations[k]),
                })
            })
            .collect();
        let sol = solve_warm(&net, &cfg, &prior, &mut crate::solver::Quiet);
        assert!(sol.poses.len() + 10 >= net.node_count(), "placed {} of {}", sol.poses.len(), net.node_count());
        // the gauge is one node of the prior (position and yaw): the map may be shifted by that
        // node's prior error (≤ 1.5 m) and turned a little about it, but stays in the prior's
        // frame; aligned onto the truth, it has the measurements' accuracy
        let placed: Vec<Vec3> = sol.poses.iter().map(|p| p.position).collect();
        let true_of: Vec<Vec3> = sol.poses.iter().map(|p| sc.positions[truth[net.ids[p.node].as_str()]]).collect();
        let shift = placed.iter().zip(&true_of).map(|(p, t)| p - t).sum::<Vec3>() / placed.len() as f64;
        assert!(shift.norm() < 1.5, "shifted by {:.2} m", shift.norm());
        let aligned = |from: &[Vec3], to: &[Vec3]| {
            let m = kabsch(from, to, None, false);
            let mut err: Vec<f64> = from.iter().zip(to).map(|(f, t)| (m.apply(f) - t).norm()).collect();
            err.sort_by(f64::total_cmp);
            let turn = ((m.rotation.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
            (err[err.len() / 2], turn)
        };
        let (median, turn) = aligned(&placed, &true_of);
        // (held by one node's yaw, seen through its few 3° bearings, it turns by about a degree;
        // a map that lost the prior's frame would be turned at random)
        assert!(turn < 3.0, "the warm map turned by {turn:.2}° from the prior's frame");
        // the cold solve of the same measurements, without the multi-start search after
        // convergence, which warm solves do not run
        let searchless =
            SolverConfig { large: LargeConfig { repair_search: false, ..cfg.large.clone() }, ..cfg.clone() };
        let cold = solve(&net, &searchless, &mut crate::solver::Quiet);
        let from: Vec<Vec3> = cold.poses.iter().map(|p| p.position).collect();
        let to: Vec<Vec3> = cold.poses.iter().map(|p| sc.positions[truth[net.ids[p.node].as_str()]]).collect();
        let (cold_median, _) = aligned(&from, &to);
        assert!(median < 1.1 * cold_median + 0.05, "warm median {median:.2} m vs cold {cold_median:.2} m");
    }
}
