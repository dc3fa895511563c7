//! The Locate3D joint range–angle solver.
//!
//! **Objective.** With positions `X` and per-node rotations `Rᵢ` (body → world),
//! `L(X) = Σ wʳ (r̂ − ‖xⱼ − xᵢ‖)² / Σ r̂ + Σ wᶿ (1 − cos θ)`, θ the angle between the measured
//! direction `Rᵢuᵢⱼ` and the predicted `ûᵢⱼ = (xⱼ − xᵢ)/‖xⱼ − xᵢ‖`. Since `1 − cos θ = ½‖û − Ru‖²`
//! for unit vectors, the angle term is a least-squares residual on direction vectors. swarmloc
//! picks the weights that make `L` the Gaussian negative log-likelihood: `wʳ = Σ r̂ / σᵣ²`,
//! `wᶿ = 2 / σ_θ²` (σ from each record, else the configured defaults), so the normalisation by
//! `Σ r̂` is kept exactly and cancels; `angle_weight` rescales wᶿ for ablations.
//!
//! **Pipeline per connected component.**
//! 1. [`crate::orientation::yaw_clusters`]: relative yaws from reciprocal angles.
//! 2. Linear initialisation, no random restarts: every usable bearing gives
//!    `xⱼ − xᵢ = r̂ · Rz(θ_c) · vᵢⱼ` with `vᵢⱼ` the bearing in its cluster's frame and `(cos θ_c,
//!    sin θ_c)` one unknown 2-vector per cluster, so the system is linear in positions and
//!    cluster rotations. Solved by sparse Cholesky with three Huber IRLS passes.
//! 3. Nodes the angle equations do not reach are placed by multilateration from placed
//!    neighbours (≥ 3 ranges), else reported as underdetermined — never put at the origin.
//! 4. Refinement: sparse Levenberg–Marquardt over positions (optional Huber/Pseudo-Huber
//!    kernel), alternating with per-node rotations by Wahba's problem (block coordinate descent
//!    on the joint objective). Work per iteration is linear in the number of edges plus one
//!    sparse factorisation.
//! 5. Uncertainty: per-node `std_m = √tr Σᵢᵢ` from the Gauss–Newton information matrix
//!    (exact marginals up to `exact_std_max_nodes`, conditional blocks above).
//!
//! Range-only baseline: weighted SMACOF ([`crate::mds`]) with anchors held and random starts,
//! then the same LM with range residuals only.
//!
//! Gauge: hard anchors are fixed; without anchors the component's first node is held at its
//! initial position (origin) and the first cluster's yaw is 0. `anchored` is true when the
//! component has ≥ 3 anchors, or ≥ 2 with angle edges.

use crate::geometry::{rot_z, Mat3, Vec3};
use crate::mds::{smacof, SmacofConfig, StressEdge, StressProblem};
use crate::network::{Edge, MeasurementDefaults, Network};
use crate::orientation::{wahba, yaw_clusters, BearingPair};
use crate::robust::RobustKernel;
use crate::sparse::SymmetricBuilder;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SolverConfig {
    pub measurement: MeasurementDefaults,
    pub robust: RobustKernel,
    /// Kernel threshold in standard deviations.
    pub robust_delta: f64,
    pub angle_weight: f64,
    pub max_iterations: usize,
    /// LM ↔ Wahba alternations.
    pub outer_rounds: usize,
    pub range_only: bool,
    pub smacof: SmacofConfig,
    pub exact_std_max_nodes: usize,
    /// Also try a range-only (SMACOF) start when angles do not reach every node of a
    /// component up to this size; the start that refines to the lower cost wins.
    pub range_start_max_nodes: usize,
    /// Angle initialisations grown from this many different seed clusters; the one that
    /// refines to the lowest cost wins.
    pub init_seeds: usize,
    /// Sweeps of per-node relocation (fixes grossly misplaced nodes) after refinement.
    pub relocation_sweeps: usize,
    /// LM stops when an accepted step lowers the cost by less than this fraction.
    pub relative_tolerance: f64,
    /// …and no variable moves by more than this (metres, or radians for rotations).
    pub step_tolerance_m: f64,
    /// LM iterations used to screen candidate starts before the best is refined fully.
    pub screen_iterations: usize,
    /// Skip the range-only candidate when angles already place this fraction of the nodes.
    pub range_start_skip_fraction: f64,
    /// Solve each rigid subgraph on its own ([`crate::rigidity`]) instead of each connected
    /// component; the critical edges between subgraphs are not used.
    pub rigid_subgraphs: bool,
    /// The path for large networks ([`crate::large`]).
    pub large: crate::large::LargeConfig,
    /// Mean of the positive bias expected on NLOS ranges — edges at least half of whose
    /// reports are flagged `los: false` — as an exponential prior (m; 0: off). Such a range
    /// measured longer than the solution by more than σ²/μ then costs linearly, not
    /// quadratically: the MAP cost with the link's bias minimised out ([`RobustKernel::range`]).
    /// The offline rounds ([`crate::rounds::ablation_ladder`]) keep it off.
    pub nlos_bias_prior_m: f64,
    /// ...applied to a network only where at least this share of its edges are NLOS so: where
    /// NLOS is rare, many of the flags are on LOS links, and the prior costs accuracy.
    pub nlos_bias_prior_min_share: f64,
}

/// Whether a solved group with `anchors` anchors is in the world frame: three pin it, two do
/// when angles fix the rotation about their axis.
pub fn in_world_frame(anchors: usize, with_angles: bool) -> bool {
    anchors >= 3 || (anchors >= 2 && with_angles)
}

fn mostly_nlos(e: &crate::network::Edge) -> bool {
    e.nlos_reports > 0 && 2 * e.nlos_reports >= e.reports
}

impl SolverConfig {
    /// κ = σ/μ of an edge's one-sided range cost, when the NLOS bias prior applies to it: at
    /// least half of its reports flagged it NLOS (a window of ten reports of a LOS link often
    /// holds one wrong flag).
    pub fn one_sided(&self, e: &crate::network::Edge) -> Option<f64> {
        (self.nlos_bias_prior_m > 0.0 && mostly_nlos(e)).then(|| e.range_std_m / self.nlos_bias_prior_m)
    }

    /// This config for `net`: the NLOS bias prior switched off where too few of its edges are
    /// mostly flagged NLOS (`nlos_bias_prior_min_share`).
    fn for_network(&self, net: &Network) -> std::borrow::Cow<'_, SolverConfig> {
        let flagged = net.edges.iter().filter(|e| mostly_nlos(e)).count();
        let share = flagged as f64 / net.edges.len().max(1) as f64;
        if self.nlos_bias_prior_m > 0.0 && share < self.nlos_bias_prior_min_share {
            std::borrow::Cow::Owned(SolverConfig { nlos_bias_prior_m: 0.0, ..self.clone() })
        } else {
            std::borrow::Cow::Borrowed(self)
        }
    }
}

impl Default for SolverConfig {
    fn default() -> Self {
        Self {
            measurement: MeasurementDefaults::default(),
            robust: RobustKernel::Huber,
            robust_delta: 2.0,
            angle_weight: 1.0,
            max_iterations: 50,
            outer_rounds: 2,
            range_only: false,
            smacof: SmacofConfig::default(),
            exact_std_max_nodes: 300,
            range_start_max_nodes: 2000,
            init_seeds: 3,
            relocation_sweeps: 3,
            relative_tolerance: 1e-7,
            step_tolerance_m: 1e-4,
            screen_iterations: 30,
            range_start_skip_fraction: 0.9,
            rigid_subgraphs: true,
            large: crate::large::LargeConfig::default(),
            nlos_bias_prior_m: 1.0,
            nlos_bias_prior_min_share: 0.4,
        }
    }
}

/// Pipeline stages, for timing and progress reported by the caller.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    Orientation,
    Init,
    Refine,
    /// Part of `Refine`: the large path's basin repairs after convergence, with the global
    /// iterations they trigger (networks up to `repair_passes_max_nodes`).
    Search,
    Uncertainty,
}

impl Stage {
    pub const ALL: [Stage; 5] = [Stage::Orientation, Stage::Init, Stage::Refine, Stage::Search, Stage::Uncertainty];
    pub fn name(self) -> &'static str {
        match self {
            Stage::Orientation => "orientation",
            Stage::Init => "init",
            Stage::Refine => "refine",
            Stage::Search => "search",
            Stage::Uncertainty => "uncertainty",
        }
    }
    /// The stage this one is a part of (its time is counted there too).
    pub fn within(self) -> Option<Stage> {
        match self {
            Stage::Search => Some(Stage::Refine),
            _ => None,
        }
    }
}

/// Receives stage boundaries and progress; the core never reads a clock itself.
pub trait StageObserver {
    fn enter(&mut self, _stage: Stage) {}
    fn leave(&mut self, _stage: Stage) {}
    fn progress(&mut self, _component: usize, _components: usize, _nodes: usize) {}
    /// A step inside a component: `what` (e.g. "screening start"), `done` of `total`, and the
    /// current cost when known.
    fn step(&mut self, _what: &str, _done: usize, _total: usize, _cost: Option<f64>) {}
}

/// An observer that ignores everything.
pub struct Quiet;
impl StageObserver for Quiet {}

#[derive(Clone, Debug, PartialEq)]
pub struct NodePose {
    pub node: usize,
    pub position: Vec3,
    /// Full rotation when the yaw is observable.
    pub rotation: Option<Mat3>,
    /// IMU (roll, pitch) when the rotation is unknown.
    pub roll_pitch: Option<(f64, f64)>,
    pub std_m: Option<f64>,
    pub subgraph: usize,
    pub anchored: bool,
}

/// How a component's last refinement ended (`solve`'s summary and `--json`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "end", rename_all = "snake_case")]
pub enum RefinementEnd {
    /// An iteration's gain fell below the relative tolerance (and, where the rule asks, its
    /// nodes' motion below the step tolerance).
    Converged,
    /// No damped step lowered the cost any more.
    Stalled,
    /// The iteration cap came first while the map was still improving: more iterations would
    /// move it further. `median_step_m`: how far the last step moved the median node.
    IterationCap { iterations: usize, median_step_m: f64 },
    /// The large path's time budget (`[large] time_budget_s`, s) came first, after `iterations`.
    TimeBudget { iterations: usize, budget_s: f64 },
}

impl RefinementEnd {
    /// The median node motion of a step (see [`node_motions`]).
    fn median_step(step: &[f64], pos: &[usize]) -> f64 {
        let moved = node_motions(step, pos);
        moved.get(moved.len().saturating_sub(1) / 2).copied().unwrap_or(0.0)
    }
}

/// How far a step moves each node, in increasing order (`pos`: each node's first position
/// variable in `step`, `usize::MAX` for a node without).
pub(crate) fn node_motions(step: &[f64], pos: &[usize]) -> Vec<f64> {
    let mut moved: Vec<f64> = pos
        .iter()
        .filter(|&&v| v != usize::MAX)
        .map(|&v| Vec3::new(step[v], step[v + 1], step[v + 2]).norm())
        .collect();
    moved.sort_by(f64::total_cmp);
    moved
}

impl std::fmt::Display for RefinementEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Converged => write!(f, "converged"),
            Self::Stalled => write!(f, "stalled: no step lowered the cost"),
            Self::IterationCap { iterations, median_step_m } => write!(
                f,
                "not converged at the cap of {iterations} iterations: the last step moved the median node {median_step_m:.3} m"
            ),
            Self::TimeBudget { iterations, budget_s } => {
                write!(f, "stopped by its time budget of {budget_s:.2} s after {iterations} iterations")
            }
        }
    }
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum UnplacedReason {
    /// The node appears in the log but has no range edge.
    NoUsableEdge,
    /// No angle reaches it and its `ranges` cannot fix it (fewer than three, or no localised
    /// neighbour).
    Underdetermined { ranges: usize },
    /// The component's linear system could not be solved.
    SolveFailed,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct ComponentReport {
    pub id: usize,
    pub nodes: usize,
    pub edges: usize,
    pub anchors: usize,
    pub anchored: bool,
    pub clusters: usize,
    pub placed_by_angles: usize,
    pub placed_by_ranges: usize,
    pub lm_iterations: usize,
    /// How the last refinement ended (`None`: none ran).
    pub refinement: Option<RefinementEnd>,
    pub initial_cost: f64,
    pub final_cost: f64,
    pub reciprocal_outliers: usize,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct SolveReport {
    pub nodes: usize,
    pub edges: usize,
    pub bearings_used: usize,
    /// Tiles the largest component was solved by ([`crate::tiles`]); 0: solved whole.
    pub tiles: usize,
    pub components: Vec<ComponentReport>,
    pub unplaced: Vec<(usize, UnplacedReason)>,
}

#[derive(Clone, Debug, Default)]
pub struct Solution {
    pub poses: Vec<NodePose>,
    pub report: SolveReport,
}

/// A known earlier estimate of one node, for warm starts (previous round, stitched map).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PriorPose {
    pub position: Vec3,
    pub rotation: Option<Mat3>,
}

/// Solves every rigid subgraph of `net` (every connected component when
/// `cfg.rigid_subgraphs` is off); networks of `cfg.large.min_nodes` or more take the
/// large-network path ([`crate::large`]) unless the solve is range-only.
pub fn solve(net: &Network, cfg: &SolverConfig, obs: &mut dyn StageObserver) -> Solution {
    let cfg = &*cfg.for_network(net);
    if takes_large_path(net, cfg) {
        return crate::large::solve(net, cfg, obs);
    }
    let part = rigid_partition(net, cfg);
    solve_from(net, cfg, None, part.as_deref(), obs)
}

/// The rigid subgraph of each node, when the config asks for them (range-only solves keep
/// connected components: without angles the translation-only model does not apply).
fn rigid_partition(net: &Network, cfg: &SolverConfig) -> Option<Vec<usize>> {
    (cfg.rigid_subgraphs && !cfg.range_only).then(|| {
        let hard: Vec<usize> = net.anchors.iter().filter(|(_, a)| a.std_m == 0.0).map(|(&i, _)| i).collect();
        crate::rigidity::decompose(net.node_count(), &crate::rigidity::rigid_edges(net), &hard).subgraph_of
    })
}

/// Like [`solve`], but starts each component from `prior` (indexed like `net.ids`) when it
/// covers at least half of the component's nodes: the rest are placed by ranges and the whole
/// component refined. The prior's frame is kept (its first node, or the anchors, hold the
/// gauge). Components the prior does not cover are solved cold.
pub fn solve_warm(
    net: &Network,
    cfg: &SolverConfig,
    prior: &[Option<PriorPose>],
    obs: &mut dyn StageObserver,
) -> Solution {
    solve_warm_reusing(net, cfg, prior, obs, &mut crate::large::Analysis::default())
}

/// [`solve_warm`] for one of a sequence of solves of a network that changes little (a
/// leader's rounds): on the large-network path the refinement reuses `analysis`, the last
/// one's symbolic factorisation, where the pattern allows ([`crate::large::Analysis`]).
pub fn solve_warm_reusing(
    net: &Network,
    cfg: &SolverConfig,
    prior: &[Option<PriorPose>],
    obs: &mut dyn StageObserver,
    analysis: &mut crate::large::Analysis,
) -> Solution {
    let cfg = &*cfg.for_network(net);
    if takes_large_path(net, cfg) {
        return crate::large::solve_warm_reusing(net, cfg, prior, obs, analysis);
    }
    let part = rigid_partition(net, cfg);
    solve_from(net, cfg, Some((prior, true)), part.as_deref(), obs)
}

/// Like [`solve`] (every cold start is tried), with `prior` as one more candidate start
/// where it covers at least half of a component: the lowest cost wins.
pub fn solve_with_candidate(
    net: &Network,
    cfg: &SolverConfig,
    prior: &[Option<PriorPose>],
    obs: &mut dyn StageObserver,
) -> Solution {
    let cfg = &*cfg.for_network(net);
    if takes_large_path(net, cfg) {
        // the cold start and the prior, each refined: the lower cost wins
        let cost = |s: &Solution| s.report.components.iter().map(|c| c.final_cost).sum::<f64>();
        let cold = crate::large::solve(net, cfg, obs);
        let warm = crate::large::solve_warm(net, cfg, prior, obs);
        let placed = |s: &Solution| s.poses.len();
        return if (placed(&warm), -cost(&warm)) >= (placed(&cold), -cost(&cold)) { warm } else { cold };
    }
    let part = rigid_partition(net, cfg);
    solve_from(net, cfg, Some((prior, false)), part.as_deref(), obs)
}

/// Networks of `cfg.large.min_nodes` or more, unless range-only, take [`crate::large`].
fn takes_large_path(net: &Network, cfg: &SolverConfig) -> bool {
    !cfg.range_only && net.node_count() >= cfg.large.min_nodes
}

/// `prior`: the estimate and whether it replaces the cold starts (warm) or joins them;
/// `partition`: solve these groups (rigid subgraphs) instead of the connected components.
fn solve_from(
    net: &Network,
    cfg: &SolverConfig,
    prior: Option<(&[Option<PriorPose>], bool)>,
    partition: Option<&[usize]>,
    obs: &mut dyn StageObserver,
) -> Solution {
    let n = net.node_count();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for e in &net.edges {
        let (a, b) = (find(&mut parent, e.a), find(&mut parent, e.b));
        if a != b {
            parent[a.max(b)] = a.min(b);
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut gid: HashMap<usize, usize> = HashMap::new();
    let mut degree = vec![0usize; n];
    for e in &net.edges {
        degree[e.a] += 1;
        degree[e.b] += 1;
    }
    let mut sol = Solution::default();
    sol.report.nodes = n;
    sol.report.edges = net.edges.len();
    for i in 0..n {
        if degree[i] == 0 {
            if let Some(a) = net.anchors.get(&i) {
                // an anchor with no edges is still a known position
                sol.poses.push(known_anchor(net, i, a));
            } else {
                sol.report.unplaced.push((i, UnplacedReason::NoUsableEdge));
            }
            continue;
        }
        let r = partition.map_or_else(|| find(&mut parent, i), |p| p[i]);
        let g = *gid.entry(r).or_insert_with(|| {
            groups.push(Vec::new());
            groups.len() - 1
        });
        groups[g].push(i);
    }
    if partition.is_some() {
        // a lone node of a partition has only critical edges: not placed (anchors are known)
        groups.retain(|nodes| {
            let &[i] = nodes.as_slice() else { return true };
            if let Some(a) = net.anchors.get(&i) {
                sol.poses.push(known_anchor(net, i, a));
            } else {
                let ranges = net.edges.iter().filter(|e| e.a == i || e.b == i).count();
                sol.report.unplaced.push((i, UnplacedReason::Underdetermined { ranges }));
            }
            false
        });
    }
    let total = groups.len();
    for (k, nodes) in groups.iter().enumerate() {
        obs.progress(k, total, nodes.len());
        let local = LocalProblem::new(net, nodes);
        let local_prior: Option<(Vec<Option<PriorPose>>, bool)> = prior.and_then(|(p, replace)| {
            let w: Vec<Option<PriorPose>> = nodes.iter().map(|&g| p.get(g).copied().flatten()).collect();
            (w.iter().filter(|x| x.is_some()).count() * 2 >= nodes.len()).then_some((w, replace))
        });
        let (poses, report, unplaced) = match local_prior {
            Some((w, true)) => local.solve_warm(&w, cfg, k, obs),
            Some((w, false)) => local.solve(cfg, k, Some(&w), obs),
            None => local.solve(cfg, k, None, obs),
        };
        sol.report.bearings_used += local.bearing_count();
        sol.poses.extend(poses);
        sol.report.unplaced.extend(unplaced);
        sol.report.components.push(report);
    }
    // subgraph ids for lone anchors
    let next = sol.report.components.len();
    for p in &mut sol.poses {
        if p.subgraph == usize::MAX {
            p.subgraph = next;
        }
    }
    sol.poses.sort_by_key(|p| p.node);
    sol
}

/// The incremental angle initialisation over a whole network (first seed cluster, ambiguous
/// yaws deferred), aligned to its anchors: the start of the large-network path. Per node the
/// position and rotation where it placed them.
/// Per node: position and rotation where a start placed them.
pub(crate) type StartPoses = (Vec<Option<Vec3>>, Vec<Option<Mat3>>);

pub(crate) fn angle_growth(net: &Network) -> Option<StartPoses> {
    let n = net.node_count();
    let all: Vec<usize> = (0..n).collect();
    let local = LocalProblem::new(net, &all);
    let clusters = yaw_clusters(&local.net);
    let st = local.init_linear(&clusters, 0, true)?;
    Some(((0..n).map(|i| st.placed[i].then_some(st.x[i])).collect(), st.rot))
}

/// An anchor placed by its known position alone (no edge solves it); its subgraph id is
/// assigned after the solved ones.
fn known_anchor(net: &Network, i: usize, a: &crate::network::Anchor) -> NodePose {
    NodePose {
        node: i,
        position: a.position,
        rotation: None,
        roll_pitch: net.attitude.get(&i).copied(),
        std_m: Some(a.std_m),
        subgraph: usize::MAX,
        anchored: true,
    }
}

/// The nodes held fixed: the hard anchors, or (none) the first placed node (the gauge).
fn gauge(fixed: &[bool], placed: &[bool]) -> Vec<bool> {
    let mut hold = fixed.to_vec();
    if !hold.iter().any(|&h| h) {
        if let Some(first) = placed.iter().position(|&p| p) {
            hold[first] = true;
        }
    }
    hold
}

/// A refined start: final cost, state, held nodes, unplaced-node neighbour counts, nodes placed by ranges.
type Refined = (f64, State, Vec<bool>, HashMap<usize, usize>, usize);

/// One connected component re-indexed locally (`global[i]` is the network index).
struct LocalProblem {
    net: Network,
    global: Vec<usize>,
    /// `net.adjacency()`, built once: every stage and every start walks it.
    adj: Vec<Vec<usize>>,
}

struct State {
    x: Vec<Vec3>,
    rot: Vec<Option<Mat3>>,
    placed: Vec<bool>,
}

impl LocalProblem {
    fn new(net: &Network, nodes: &[usize]) -> Self {
        let sub = net.induced(nodes);
        let adj = sub.adjacency();
        Self { net: sub, global: nodes.to_vec(), adj }
    }

    fn bearing_count(&self) -> usize {
        self.net.edges.iter().map(|e| usize::from(e.bearing_ab.is_some()) + usize::from(e.bearing_ba.is_some())).sum()
    }

    fn solve(
        &self,
        cfg: &SolverConfig,
        id: usize,
        candidate: Option<&[Option<PriorPose>]>,
        obs: &mut dyn StageObserver,
    ) -> (Vec<NodePose>, ComponentReport, Vec<(usize, UnplacedReason)>) {
        let n = self.net.node_count();
        let (has_angles, mut report) = self.component_report(cfg, id);
        let mut unplaced = Vec::new();
        let fixed = self.hard_anchors();

        // candidate starts: the angle initialisation (completed by SMACOF over ranges) and,
        // when angles do not reach every node of a small component, a pure range start too
        let mut starts: Vec<State> = Vec::new();
        if cfg.range_only {
            obs.enter(Stage::Init);
            starts.extend(self.init_smacof(cfg));
            obs.leave(Stage::Init);
        } else {
            obs.enter(Stage::Orientation);
            let clusters = yaw_clusters(&self.net);
            report.clusters = clusters.size.len();
            report.reciprocal_outliers = clusters.outlier_edges;
            obs.leave(Stage::Orientation);
            obs.enter(Stage::Init);
            // two growth policies (defer ambiguous single-link yaws, or take the best yaw at
            // once) from each seed cluster: neither wins everywhere, the cost decides
            for rank in 0..cfg.init_seeds.max(1) {
                for defer in [true, false] {
                    if let Some(st) = self.init_linear(&clusters, rank, defer) {
                        report.placed_by_angles = report.placed_by_angles.max(st.placed.iter().filter(|&&p| p).count());
                        starts.push(st);
                    }
                }
            }
            let coverage = report.placed_by_angles as f64 / n.max(1) as f64;
            if report.placed_by_angles < n && coverage < cfg.range_start_skip_fraction && n <= cfg.range_start_max_nodes
            {
                starts.extend(self.init_smacof(cfg));
            }
            obs.leave(Stage::Init);
        }
        if let Some(prior) = candidate {
            starts.push(self.prior_state(prior, !cfg.range_only));
        }
        if starts.is_empty() {
            unplaced.extend((0..n).map(|i| (self.global[i], UnplacedReason::SolveFailed)));
            return (Vec::new(), report, unplaced);
        }
        // screen every start with a short LM, then refine the best one fully
        let screen_cfg = SolverConfig { max_iterations: cfg.screen_iterations, relocation_sweeps: 0, ..cfg.clone() };
        let several = starts.len() > 1;
        let total_starts = starts.len();
        let mut best: Option<Refined> = None;
        // starts are independent: screened in parallel (completion + short LM, timed as
        // refine), collected in order so the choice is deterministic
        obs.step("screening starts", 0, total_starts, None);
        obs.enter(Stage::Refine);
        let screened: Vec<(Refined, ComponentReport)> = starts
            .into_par_iter()
            .enumerate()
            .map(|(k, mut st)| {
                let mut rep = ComponentReport::default();
                let before = st.placed.iter().filter(|&&p| p).count();
                let weak = self.place_by_ranges(&mut st, cfg);
                let by_ranges = st.placed.iter().filter(|&&p| p).count() - before;
                // gauge: hard anchors, else the first placed node
                let hold = gauge(&fixed, &st.placed);
                let run_cfg = if several { &screen_cfg } else { cfg };
                let cost = self.refine(&mut st, &hold, run_cfg, has_angles, k, &mut rep);
                ((cost, st, hold, weak, by_ranges), rep)
            })
            .collect();
        obs.leave(Stage::Refine);
        for (k, ((cost, st, hold, weak, by_ranges), rep)) in screened.into_iter().enumerate() {
            if k == 0 {
                report.initial_cost = rep.initial_cost;
            }
            report.lm_iterations += rep.lm_iterations;
            // compare starts on equal terms: placed count first, then cost
            let placed_now = st.placed.iter().filter(|&&p| p).count();
            let better = match &best {
                None => true,
                Some((c, b, ..)) => {
                    let pb = b.placed.iter().filter(|&&p| p).count();
                    placed_now > pb || (placed_now == pb && cost < *c)
                }
            };
            if better {
                best = Some((cost, st, hold, weak, by_ranges));
                // (with several starts, the best one's full refinement below reports its own)
                report.refinement = rep.refinement;
            }
        }
        if several {
            if let Some((cost, st, hold, ..)) = best.as_mut() {
                obs.step("refining the best start", 1, 1, Some(*cost));
                obs.enter(Stage::Refine);
                *cost = self.refine(st, hold, cfg, has_angles, usize::MAX, &mut report);
                obs.leave(Stage::Refine);
            }
        }
        let Some((final_cost, st, hold, weak, by_ranges)) = best else {
            return (Vec::new(), report, unplaced);
        };
        report.final_cost = final_cost;
        report.placed_by_ranges = by_ranges;
        let (poses, more) = self.finish(&st, &hold, &weak, cfg, has_angles, &report, obs);
        unplaced.extend(more);
        (poses, report, unplaced)
    }

    /// Refines a component from a prior estimate (see [`solve_warm`]).
    fn solve_warm(
        &self,
        prior: &[Option<PriorPose>],
        cfg: &SolverConfig,
        id: usize,
        obs: &mut dyn StageObserver,
    ) -> (Vec<NodePose>, ComponentReport, Vec<(usize, UnplacedReason)>) {
        let (has_angles, mut report) = self.component_report(cfg, id);
        let mut st = self.prior_state(prior, has_angles);
        let hold = gauge(&self.hard_anchors(), &st.placed);
        let before = st.placed.iter().filter(|&&p| p).count();
        obs.enter(Stage::Init);
        let weak = self.place_by_ranges(&mut st, cfg);
        obs.leave(Stage::Init);
        report.placed_by_ranges = st.placed.iter().filter(|&&p| p).count() - before;
        obs.enter(Stage::Refine);
        report.final_cost = self.refine(&mut st, &hold, cfg, has_angles, 0, &mut report);
        obs.leave(Stage::Refine);
        let (poses, unplaced) = self.finish(&st, &hold, &weak, cfg, has_angles, &report, obs);
        (poses, report, unplaced)
    }

    /// Whether the component's angles are used, and its report before solving.
    fn component_report(&self, cfg: &SolverConfig, id: usize) -> (bool, ComponentReport) {
        let has_angles = !cfg.range_only && self.net.edges.iter().any(Edge::has_angle);
        let anchors = self.net.anchors.len();
        let anchored = in_world_frame(anchors, has_angles);
        let report = ComponentReport {
            id,
            nodes: self.net.node_count(),
            edges: self.net.edges.len(),
            anchors,
            anchored,
            ..Default::default()
        };
        (has_angles, report)
    }

    /// Nodes that are anchors with a known position (`std_m` 0).
    fn hard_anchors(&self) -> Vec<bool> {
        (0..self.net.node_count()).map(|i| self.net.anchors.get(&i).is_some_and(|a| a.std_m == 0.0)).collect()
    }

    /// A state from a prior estimate; hard anchors at their known positions.
    fn prior_state(&self, prior: &[Option<PriorPose>], with_rotations: bool) -> State {
        let mut st = State {
            x: prior.iter().map(|p| p.map_or(Vec3::zeros(), |p| p.position)).collect(),
            rot: prior.iter().map(|p| if with_rotations { p.and_then(|p| p.rotation) } else { None }).collect(),
            placed: prior.iter().map(Option::is_some).collect(),
        };
        for (i, a) in &self.net.anchors {
            if a.std_m == 0.0 {
                st.x[*i] = a.position;
                st.placed[*i] = true;
            }
        }
        st
    }

    /// Uncertainty and the pose list of a refined component.
    #[allow(clippy::too_many_arguments)]
    fn finish(
        &self,
        st: &State,
        hold: &[bool],
        weak: &HashMap<usize, usize>,
        cfg: &SolverConfig,
        has_angles: bool,
        report: &ComponentReport,
        obs: &mut dyn StageObserver,
    ) -> (Vec<NodePose>, Vec<(usize, UnplacedReason)>) {
        let n = self.net.node_count();
        let id = report.id;
        let mut unplaced = Vec::new();
        obs.enter(Stage::Uncertainty);
        let std = self.uncertainty(st, hold, cfg);
        obs.leave(Stage::Uncertainty);

        let mut poses = Vec::new();
        for i in 0..n {
            if !st.placed[i] {
                unplaced.push((
                    self.global[i],
                    UnplacedReason::Underdetermined { ranges: weak.get(&i).copied().unwrap_or(0) },
                ));
                continue;
            }
            poses.push(NodePose {
                node: self.global[i],
                position: st.x[i],
                rotation: if has_angles { st.rot[i] } else { None },
                roll_pitch: self.net.attitude.get(&i).copied(),
                std_m: std[i],
                subgraph: id,
                anchored: report.anchored,
            });
        }
        (poses, unplaced)
    }

    /// Incremental linear initialisation on displacement vectors (see module docs).
    ///
    /// Units are the usable orientation clusters (unknown yaw as a (cos, sin) 2-vector) and the
    /// remaining nodes (no rotation unknown; their own bearings wait for the refinement). The
    /// seed unit fixes the frame; a unit joins once it has enough link equations to the placed
    /// set to be rigid with it (two, or one for a rotation-free node), solved by a small sparse
    /// least squares with Cauchy reweighting. A unit whose solved 2-vector is far from unit
    /// length (a sign of a wrong angle or a non-rigid joint) waits for more links.
    fn init_linear(
        &self,
        cl: &crate::orientation::YawClusters,
        seed_rank: usize,
        defer_ambiguous: bool,
    ) -> Option<State> {
        let net = &self.net;
        let n = net.node_count();
        let nc = cl.size.len();
        let mut outgoing = vec![0usize; n];
        for e in &net.edges {
            outgoing[e.a] += usize::from(e.bearing_ab.is_some());
            outgoing[e.b] += usize::from(e.bearing_ba.is_some());
        }
        let usable_cluster: Vec<bool> = (0..nc).map(|c| cl.size[c] >= 2).collect();
        let usable = |i: usize| usable_cluster[cl.cluster_of[i]] || outgoing[i] >= 2;
        // unit of each node: its cluster if usable, else its own unit
        let mut unit_of = vec![usize::MAX; n];
        let mut units: Vec<Vec<usize>> = Vec::new();
        let mut unit_rot: Vec<bool> = Vec::new();
        let mut cluster_unit: HashMap<usize, usize> = HashMap::new();
        for i in 0..n {
            if usable(i) {
                let c = cl.cluster_of[i];
                let u = *cluster_unit.entry(c).or_insert_with(|| {
                    units.push(Vec::new());
                    unit_rot.push(true);
                    units.len() - 1
                });
                unit_of[i] = u;
                units[u].push(i);
            } else {
                unit_of[i] = units.len();
                units.push(vec![i]);
                unit_rot.push(false);
            }
        }
        let mut eqs = Vec::new();
        for e in &net.edges {
            for (i, j, b) in [(e.a, e.b, e.bearing_ab), (e.b, e.a, e.bearing_ba)] {
                let Some(b) = b else { continue };
                if !usable(i) {
                    continue;
                }
                let v = rot_z(cl.yaw_rad[i]) * net.leveling(i) * b.u_body;
                let std = (e.range_std_m.powi(2) + (e.range_m * b.std_rad).powi(2)).sqrt();
                eqs.push(LinEq { i, j, v, r: e.range_m, std });
            }
        }
        let mut eqs_of = vec![Vec::new(); n];
        for (k, q) in eqs.iter().enumerate() {
            eqs_of[q.i].push(k);
            eqs_of[q.j].push(k);
        }
        let nu = units.len();
        // seed candidates: the first node's cluster, then the largest clusters
        let mut seeds: Vec<usize> = Vec::new();
        if unit_rot[unit_of[0]] && units[unit_of[0]].len() >= 2 {
            seeds.push(unit_of[0]);
        }
        let mut by_size: Vec<usize> = (0..nu).filter(|&u| unit_rot[u] && !seeds.contains(&u)).collect();
        by_size.sort_by_key(|&u| (std::cmp::Reverse(units[u].len()), u));
        seeds.extend(by_size);
        let seed = *seeds.get(seed_rank)?;
        let mut x = vec![Vec3::zeros(); n];
        let mut placed = vec![false; n];
        let mut theta = vec![0.0f64; nu]; // yaw of each unit's frame
        let mut done = vec![false; nu];
        // seed: first node at the origin, yaw 0
        let seed_fixed = units[seed][0];
        placed[seed_fixed] = true;
        let adj = &self.adj;
        let g = Growth { net, adj, eqs: &eqs, eqs_of: &eqs_of, unit_of: &unit_of };
        let all_known = vec![true; nu];
        let res = solve_unit(
            &g,
            &units[seed],
            seed,
            false,
            &Placed { x: &x, placed: &placed, theta: &theta, yaw_known: &all_known },
            Some(seed_fixed),
        )?;
        for (&i, p) in units[seed].iter().zip(&res.0) {
            x[i] = *p;
            placed[i] = true;
        }
        done[seed] = true;
        let mut rejected = (0usize, 0usize, 0usize); // singular, not rigid, failed checks
                                                     // whose yaw is known: a placed measuring node's bearings are usable only then
        let mut yaw_known = vec![false; nu];
        yaw_known[seed] = unit_rot[seed];
        type Queue = std::collections::BinaryHeap<(usize, std::cmp::Reverse<usize>)>;
        let mut range_links = vec![0usize; n];
        let mut unit_range_links = vec![0usize; nu];
        let mut range_queue = Queue::new();
        let mut unit_range_queue = Queue::new();
        let bump_ranges = |node: usize,
                           range_links: &mut Vec<usize>,
                           unit_range_links: &mut Vec<usize>,
                           q: &mut Queue,
                           uq: &mut Queue,
                           placed: &[bool]| {
            for &k in &adj[node] {
                let w = net.edges[k].other(node);
                if placed[w] {
                    continue;
                }
                range_links[w] += 1;
                let u = unit_of[w];
                unit_range_links[u] += 1;
                if units[u].len() == 1 {
                    if range_links[w] >= 4 {
                        q.push((range_links[w], std::cmp::Reverse(w)));
                    }
                } else if unit_range_links[u] >= 4 {
                    uq.push((unit_range_links[u], std::cmp::Reverse(u)));
                }
            }
        };
        let mut unit_range_tried = vec![0usize; nu];
        let mut deferred: Vec<(usize, usize)> = Vec::new();
        let mut relaxed: std::collections::HashSet<usize> = std::collections::HashSet::new();
        let mut links = vec![0usize; nu];
        let mut tried_at = vec![0usize; nu];
        let mut heap = std::collections::BinaryHeap::new();
        let bump = |node: usize,
                    links: &mut Vec<usize>,
                    heap: &mut std::collections::BinaryHeap<(usize, std::cmp::Reverse<usize>)>,
                    placed: &[bool],
                    done: &[bool],
                    yaw_known: &[bool]| {
            for &k in &eqs_of[node] {
                let q = &eqs[k];
                let other = if q.i == node { q.j } else { q.i };
                let u = unit_of[other];
                if done[u] || placed[other] {
                    continue;
                }
                // an equation measured by a placed node needs that node's yaw: it has one
                // exactly when it belongs to a rotation unit
                if q.i == node && !yaw_known[unit_of[node]] {
                    continue;
                }
                links[u] += 1;
                heap.push((links[u], std::cmp::Reverse(u)));
            }
        };
        for &i in &units[seed] {
            bump(i, &mut links, &mut heap, &placed, &done, &yaw_known);
            bump_ranges(i, &mut range_links, &mut unit_range_links, &mut range_queue, &mut unit_range_queue, &placed);
        }
        let mut by_ranges = 0usize;
        loop {
            // each branch yields one registration (unit, positions of its nodes, yaw, yaw known,
            // placed by ranges) or moves on; the single block after the match commits it
            let (u, pos, th, yaw_ok, via_ranges) = match heap.pop() {
                Some((count, std::cmp::Reverse(u))) => {
                    if done[u] || count != links[u] || count <= tried_at[u] {
                        continue;
                    }
                    tried_at[u] = count;
                    let mut ambiguous = false;
                    let attempt = if unit_rot[u] && count < 2 {
                        let strict = defer_ambiguous && !relaxed.remove(&u);
                        register_by_ranges(
                            &g,
                            &units[u],
                            u,
                            &Placed { x: &x, placed: &placed, theta: &theta, yaw_known: &yaw_known },
                            strict,
                            &mut ambiguous,
                        )
                    } else {
                        solve_unit(
                            &g,
                            &units[u],
                            u,
                            unit_rot[u],
                            &Placed { x: &x, placed: &placed, theta: &theta, yaw_known: &yaw_known },
                            None,
                        )
                    };
                    if ambiguous {
                        deferred.push((count, u));
                    }
                    match attempt {
                        None => {
                            rejected.0 += 1;
                            continue;
                        }
                        Some((pos, _, false)) => {
                            if pos.is_empty() {
                                rejected.1 += 1;
                            } else {
                                rejected.2 += 1;
                            }
                            continue;
                        }
                        Some((pos, th, true)) => (u, pos, th, unit_rot[u], false),
                    }
                }
                // no bearing registration left: place a lone node from ≥ 4 ranges
                None => match range_queue.pop() {
                    Some((rc, std::cmp::Reverse(w))) => {
                        if placed[w] || rc != range_links[w] {
                            continue;
                        }
                        let nb: Vec<(Vec3, f64, f64)> = adj[w]
                            .iter()
                            .map(|&k| &net.edges[k])
                            .filter(|e| placed[e.other(w)])
                            .map(|e| (x[e.other(w)], e.range_m, e.range_std_m))
                            .collect();
                        let (p, rms) = multilaterate(&nb);
                        if rms > 3.0 {
                            continue;
                        }
                        let u = unit_of[w];
                        // yaw from its own bearings to placed nodes, if any
                        let (mut sn, mut cs) = (0.0, 0.0);
                        if unit_rot[u] {
                            for &k in &eqs_of[w] {
                                let q = &eqs[k];
                                if q.i == w && placed[q.j] {
                                    let d = (x[q.j] - p).normalize();
                                    sn += q.v.x * d.y - q.v.y * d.x;
                                    cs += q.v.x * d.x + q.v.y * d.y;
                                }
                            }
                        }
                        let yaw_ok = sn != 0.0 || cs != 0.0;
                        (u, vec![p], if yaw_ok { sn.atan2(cs) } else { theta[u] }, yaw_ok, true)
                    }
                    // …or register a whole cluster rigidly by its ranges
                    None => match unit_range_queue.pop() {
                        Some((uc, std::cmp::Reverse(u))) => {
                            if done[u] || uc != unit_range_links[u] || uc <= unit_range_tried[u] {
                                continue;
                            }
                            unit_range_tried[u] = uc;
                            let Some((pos, th)) = register_unit_by_ranges(
                                &g,
                                &units[u],
                                u,
                                &Placed { x: &x, placed: &placed, theta: &theta, yaw_known: &yaw_known },
                            ) else {
                                continue;
                            };
                            (u, pos, th, unit_rot[u], true)
                        }
                        // nothing unambiguous left: take the best-linked deferred unit with its
                        // best yaw, then resume strict growth
                        None => {
                            deferred.retain(|&(_, u)| !done[u]);
                            deferred.sort_unstable();
                            let Some((_, u)) = deferred.pop() else { break };
                            relaxed.insert(u);
                            tried_at[u] = 0;
                            heap.push((links[u], std::cmp::Reverse(u)));
                            continue;
                        }
                    },
                },
            };
            if via_ranges {
                by_ranges += pos.len();
            }
            theta[u] = th;
            done[u] = true;
            yaw_known[u] = yaw_ok;
            for (&i, p) in units[u].iter().zip(&pos) {
                x[i] = *p;
                placed[i] = true;
            }
            for &i in &units[u] {
                bump(i, &mut links, &mut heap, &placed, &done, &yaw_known);
                bump_ranges(
                    i,
                    &mut range_links,
                    &mut unit_range_links,
                    &mut range_queue,
                    &mut unit_range_queue,
                    &placed,
                );
            }
        }
        tracing::debug!(by_ranges, "incremental init: nodes placed by multilateration");
        let mut rot = vec![None; n];
        for i in 0..n {
            if placed[i] && yaw_known[unit_of[i]] {
                rot[i] = Some(rot_z(theta[unit_of[i]] + cl.yaw_rad[i]) * net.leveling(i));
            }
        }
        tracing::debug!(
            singular = rejected.0,
            not_rigid = rejected.1,
            failed_checks = rejected.2,
            "incremental init rejections"
        );
        tracing::debug!(
            units = nu,
            placed = placed.iter().filter(|&&p| p).count(),
            equations = eqs.len(),
            "incremental init"
        );
        // peg the frame to the anchors: yaw + translation with ≥ 2, translation with 1
        let anchored: Vec<usize> = (0..n).filter(|i| placed[*i] && net.anchors.contains_key(i)).collect();
        if !anchored.is_empty() {
            let from: Vec<Vec3> = anchored.iter().map(|&i| x[i]).collect();
            let to: Vec<Vec3> = anchored.iter().map(|&i| net.anchors[&i].position).collect();
            let m = if anchored.len() >= 2 {
                crate::geometry::kabsch(&from, &to, None, true)
            } else {
                crate::geometry::RigidMotion { rotation: Mat3::identity(), translation: to[0] - from[0] }
            };
            for i in 0..n {
                if placed[i] {
                    x[i] = m.apply(&x[i]);
                    rot[i] = rot[i].map(|r| m.rotation * r);
                }
            }
            for &i in &anchored {
                x[i] = net.anchors[&i].position;
            }
        }
        // a lone seed in its own frame is no start
        if anchored.is_empty() && placed.iter().filter(|&&p| p).count() < 2 {
            return None;
        }
        Some(State { x, rot, placed })
    }

    /// Which nodes ranges alone can hold: `fixed` nodes (placed by angles) and anchors always,
    /// and every other node that keeps at least three neighbours in the set — the 3-core of
    /// the range graph, by repeated pruning. A node whose ranges all lead to nodes that are
    /// themselves not held is not localised (it would only be a guess).
    fn range_core(&self, fixed: &[bool]) -> Vec<bool> {
        let n = self.net.node_count();
        let mut keep = vec![true; n];
        let held = |i: usize| fixed[i] || self.net.anchors.contains_key(&i);
        loop {
            let mut changed = false;
            for i in 0..n {
                if keep[i] && !held(i) && self.adj[i].iter().filter(|&&k| keep[self.net.edges[k].other(i)]).count() < 3
                {
                    keep[i] = false;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        keep
    }

    /// The range edges as SMACOF stress terms, weighted by inverse variance.
    fn stress_edges(&self) -> Vec<StressEdge> {
        self.net
            .edges
            .iter()
            .map(|e| StressEdge { i: e.a, j: e.b, delta: e.range_m, weight: 1.0 / e.range_std_m.powi(2) })
            .collect()
    }

    /// Range-only start: SMACOF with anchors held.
    fn init_smacof(&self, cfg: &SolverConfig) -> Option<State> {
        let n = self.net.node_count();
        let edges = self.stress_edges();
        let fixed = (0..n).map(|i| self.net.anchors.get(&i).map(|a| a.position)).collect();
        let p = StressProblem { n, dims: 3, edges, fixed, heights: None };
        let r = smacof(&p, &cfg.smacof, &[]).ok()?;
        let placed = self.range_core(&vec![false; n]);
        Some(State { x: r.positions, rot: vec![None; n], placed })
    }

    /// Places the nodes the angle equations did not reach: weighted SMACOF over the range
    /// edges with the already placed nodes held fixed and random starts for the others. A node
    /// with fewer than three ranges (and no angle) stays unplaced. Returns, for nodes left
    /// unplaced, how many range neighbours they have.
    fn place_by_ranges(&self, st: &mut State, cfg: &SolverConfig) -> HashMap<usize, usize> {
        let n = self.net.node_count();
        let adj = &self.adj;
        let missing: Vec<usize> = (0..n).filter(|&i| !st.placed[i]).collect();
        if !missing.is_empty() {
            let edges = self.stress_edges();
            let fixed: Vec<Option<Vec3>> = (0..n)
                .map(|i| if st.placed[i] { Some(st.x[i]) } else { self.net.anchors.get(&i).map(|a| a.position) })
                .collect();
            let p = StressProblem { n, dims: 3, edges, fixed, heights: None };
            if let Ok(r) = smacof(&p, &cfg.smacof, &[]) {
                let keep = self.range_core(&st.placed);
                for &i in &missing {
                    if keep[i] {
                        st.x[i] = r.positions[i];
                        st.placed[i] = true;
                    }
                }
            }
        }
        let mut weak = HashMap::new();
        for i in 0..n {
            if !st.placed[i] {
                weak.insert(i, adj[i].len());
            }
        }
        weak
    }

    /// Variable layout of the joint problem: a 3-vector per free position, and per node with
    /// a rotation and bearings either a yaw (roll/pitch known or too few bearings) or a
    /// 3-vector on SO(3) (`R ← R·exp([φ]×)`). With fewer than two anchors the first such
    /// node's rotation is held (rotation gauge).
    fn layout(&self, st: &State, hold: &[bool]) -> Layout {
        let n = self.net.node_count();
        let mut bearings = vec![0usize; n];
        for e in &self.net.edges {
            bearings[e.a] += usize::from(e.bearing_ab.is_some());
            bearings[e.b] += usize::from(e.bearing_ba.is_some());
        }
        let mut lay = Layout { pos: vec![usize::MAX; n], rot: vec![usize::MAX; n], rot_full: vec![false; n], nv: 0 };
        for i in 0..n {
            if st.placed[i] && !hold[i] {
                lay.pos[i] = lay.nv;
                lay.nv += 3;
            }
        }
        let mut gauge_held = self.net.anchors.len() >= 2;
        for i in 0..n {
            if !st.placed[i] || st.rot[i].is_none() || bearings[i] == 0 {
                continue;
            }
            if !gauge_held {
                gauge_held = true;
                continue;
            }
            lay.rot[i] = lay.nv;
            lay.rot_full[i] = !self.net.attitude.contains_key(&i) && bearings[i] >= 3;
            lay.nv += if lay.rot_full[i] { 3 } else { 1 };
        }
        lay
    }

    /// Robust cost at `st`; with `acc`, also the Gauss–Newton system `H`, gradient `g`, the
    /// diagonal of `H` and the per-node 3×3 position blocks.
    fn assemble(&self, st: &State, lay: &Layout, cfg: &SolverConfig, mut acc: Option<&mut Accum>) -> f64 {
        let kernel = cfg.robust;
        let delta = cfg.robust_delta;
        let mut cost = 0.0;
        for e in &self.net.edges {
            if !st.placed[e.a] || !st.placed[e.b] {
                continue;
            }
            let v = st.x[e.b] - st.x[e.a];
            let d = v.norm().max(1e-9);
            let u = v / d;
            let res = (d - e.range_m) / e.range_std_m;
            let (c, w) = kernel.range(res, delta, cfg.one_sided(e));
            cost += c;
            if let Some(acc) = acc.as_deref_mut() {
                let jb = u / e.range_std_m;
                let mut blocks: Vec<JBlock> = Vec::with_capacity(2);
                for (node, sign) in [(e.b, 1.0), (e.a, -1.0)] {
                    if lay.pos[node] != usize::MAX {
                        blocks.push(JBlock::row(lay.pos[node], Some(node), &(jb * sign)));
                    }
                }
                acc.add(&blocks, &[res, 0.0, 0.0], 1, w);
            }
            if cfg.range_only {
                continue;
            }
            for (i, j, b) in [(e.a, e.b, e.bearing_ab), (e.b, e.a, e.bearing_ba)] {
                let (Some(b), Some(r)) = (b, st.rot[i]) else { continue };
                let v = st.x[j] - st.x[i];
                let d = v.norm().max(1e-9);
                let uhat = v / d;
                let sig = b.std_rad / cfg.angle_weight.max(1e-12).sqrt();
                let m = r * b.u_body;
                let err = (uhat - m) / sig;
                let s = err.norm();
                cost += kernel.cost(s, delta);
                if let Some(acc) = acc.as_deref_mut() {
                    let w = kernel.weight(s, delta);
                    let jp = (Mat3::identity() - uhat * uhat.transpose()) / (d * sig);
                    let mut blocks: Vec<JBlock> = Vec::with_capacity(3);
                    if lay.pos[j] != usize::MAX {
                        blocks.push(JBlock::mat(lay.pos[j], Some(j), &jp, 3));
                    }
                    if lay.pos[i] != usize::MAX {
                        blocks.push(JBlock::mat(lay.pos[i], Some(i), &(-jp), 3));
                    }
                    if lay.rot[i] != usize::MAX {
                        if lay.rot_full[i] {
                            // ∂(R exp([φ]×) u)/∂φ = −R [u]×, so ∂err/∂φ = R [u]× / σ
                            let jr = r * b.u_body.cross_matrix() / sig;
                            blocks.push(JBlock::mat(lay.rot[i], None, &jr, 3));
                        } else {
                            // ∂(Rz(δψ) R u)/∂δψ = e_z × m
                            let jr = Vec3::new(m.y, -m.x, 0.0) / sig;
                            let mut mm = Mat3::zeros();
                            mm.set_column(0, &jr);
                            blocks.push(JBlock::mat(lay.rot[i], None, &mm, 1));
                        }
                    }
                    acc.add(&blocks, &[err.x, err.y, err.z], 3, w);
                }
            }
        }
        for (i, a) in &self.net.anchors {
            if lay.pos[*i] == usize::MAX || a.std_m == 0.0 {
                continue;
            }
            let res = (st.x[*i] - a.position) / a.std_m;
            let s = res.norm();
            cost += kernel.cost(s, delta);
            if let Some(acc) = acc.as_deref_mut() {
                let w = kernel.weight(s, delta);
                let blocks = [JBlock::mat(lay.pos[*i], Some(*i), &(Mat3::identity() / a.std_m), 3)];
                acc.add(&blocks, &[res.x, res.y, res.z], 3, w);
            }
        }
        if !cfg.range_only {
            cost += self.heading_terms(st, lay, cfg, acc);
        }
        cost
    }

    /// Known headings (attitude `yaw_rad`) as relative yaw residuals: node `i`'s offset from its
    /// heading, `ψᵢ − ψ̂ᵢ`, should equal the reference node's (the lowest-index node with a
    /// heading and a rotation), so the headings hold the nodes' relative yaws whatever frame the
    /// solve is in. Yaw-parameterised nodes only.
    fn heading_terms(&self, st: &State, lay: &Layout, cfg: &SolverConfig, mut acc: Option<&mut Accum>) -> f64 {
        let yaw_of = |i: usize| st.rot[i].map(|r| r[(1, 0)].atan2(r[(0, 0)]));
        let mut known: Vec<(usize, f64)> = self
            .net
            .heading
            .iter()
            .filter(|(&i, _)| st.placed[i] && !lay.rot_full[i])
            .filter_map(|(&i, &h)| yaw_of(i).map(|y| (i, crate::geometry::wrap_angle(y - h))))
            .collect();
        known.sort_by_key(|k| k.0);
        let Some(&(k, off_k)) = known.first() else { return 0.0 };
        let sig = crate::orientation::HEADING_STD_RAD * 2f64.sqrt();
        let mut cost = 0.0;
        for &(i, off_i) in &known[1..] {
            let res = crate::geometry::wrap_angle(off_i - off_k) / sig;
            cost += cfg.robust.cost(res.abs(), cfg.robust_delta);
            if let Some(acc) = acc.as_deref_mut() {
                let w = cfg.robust.weight(res.abs(), cfg.robust_delta);
                let mut blocks: Vec<JBlock> = Vec::with_capacity(2);
                for (node, sign) in [(i, 1.0), (k, -1.0)] {
                    if lay.rot[node] != usize::MAX {
                        let mut m = Mat3::zeros();
                        m[(0, 0)] = sign / sig;
                        blocks.push(JBlock::mat(lay.rot[node], None, &m, 1));
                    }
                }
                acc.add(&blocks, &[res, 0.0, 0.0], 1, w);
            }
        }
        cost
    }

    fn cost(&self, st: &State, hold: &[bool], cfg: &SolverConfig) -> f64 {
        let lay = self.layout(st, hold);
        self.assemble(st, &lay, cfg, None)
    }

    fn apply_step(&self, st: &mut State, lay: &Layout, step: &[f64]) {
        for i in 0..self.net.node_count() {
            if lay.pos[i] != usize::MAX {
                let s = lay.pos[i];
                st.x[i] += Vec3::new(step[s], step[s + 1], step[s + 2]);
            }
            if lay.rot[i] != usize::MAX {
                let s = lay.rot[i];
                if let Some(r) = st.rot[i] {
                    st.rot[i] = Some(if lay.rot_full[i] {
                        r * nalgebra::Rotation3::new(Vec3::new(step[s], step[s + 1], step[s + 2])).into_inner()
                    } else {
                        rot_z(step[s]) * r
                    });
                }
            }
        }
    }

    /// Marquardt-damped Gauss–Newton on positions and rotations jointly.
    /// Returns (initial cost, final cost, iterations, how it ended).
    fn levenberg_marquardt(
        &self,
        st: &mut State,
        hold: &[bool],
        cfg: &SolverConfig,
    ) -> (f64, f64, usize, Option<RefinementEnd>) {
        let lay = self.layout(st, hold);
        let nv = lay.nv;
        let mut cost = self.assemble(st, &lay, cfg, None);
        let initial = cost;
        if nv == 0 {
            return (cost, cost, 0, None);
        }
        let mut end = RefinementEnd::Stalled;
        let mut lambda = 1e-3;
        let mut iters = 0;
        let mut symbolic = None;
        for _ in 0..cfg.max_iterations {
            iters += 1;
            let mut acc = Accum::new(nv, self.net.node_count(), self.net.edges.len());
            self.assemble(st, &lay, cfg, Some(&mut acc));
            let mean_diag = acc.diag.iter().sum::<f64>() / nv as f64;
            let mut improved = false;
            for _attempt in 0..10 {
                let mut hd = acc.h.clone();
                for (v, &dv) in acc.diag.iter().enumerate() {
                    hd.add(v, v, lambda * dv.max(1e-6 * mean_diag) + 1e-12);
                }
                let Ok(ch) = hd.factor_cached(&mut symbolic) else {
                    lambda *= 10.0;
                    continue;
                };
                let step = ch.solve(&acc.g.iter().map(|v| -v).collect::<Vec<_>>());
                let (old_x, old_r) = (st.x.clone(), st.rot.clone());
                self.apply_step(st, &lay, &step);
                let new_cost = self.assemble(st, &lay, cfg, None);
                if new_cost.is_finite() && new_cost < cost {
                    let rel = (cost - new_cost) / cost.max(1e-300);
                    cost = new_cost;
                    lambda = (lambda / 10.0).max(1e-9);
                    // converged only when the cost stalls *and* nothing moves: along a weakly
                    // determined direction the cost is flat while positions still drift
                    let max_step = step.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                    improved = rel > cfg.relative_tolerance || max_step > cfg.step_tolerance_m;
                    if !improved {
                        end = RefinementEnd::Converged;
                    } else if iters == cfg.max_iterations {
                        let median_step_m = RefinementEnd::median_step(&step, &lay.pos);
                        end = RefinementEnd::IterationCap { iterations: iters, median_step_m };
                    }
                    break;
                }
                st.x = old_x;
                st.rot = old_r;
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        (initial, cost, iters, Some(end))
    }

    /// Joint LM rounds (filling in unknown rotations before each), then relocation sweeps.
    /// Returns the final cost.
    fn refine(
        &self,
        st: &mut State,
        hold: &[bool],
        cfg: &SolverConfig,
        has_angles: bool,
        k: usize,
        report: &mut ComponentReport,
    ) -> f64 {
        let rounds = if has_angles { cfg.outer_rounds.max(1) } else { 1 };
        let mut final_cost = f64::INFINITY;
        for round in 0..rounds {
            if has_angles {
                self.update_rotations(st, cfg, true);
            }
            let lm = self.levenberg_marquardt(st, hold, cfg);
            tracing::debug!(start = k, round, initial = lm.0, final_cost = lm.1, iterations = lm.2, "LM round");
            if round == 0 && report.initial_cost == 0.0 {
                report.initial_cost = lm.0;
            }
            final_cost = lm.1;
            report.lm_iterations += lm.2;
            report.refinement = lm.3.or(report.refinement);
        }
        for _sweep in 0..cfg.relocation_sweeps {
            let moved = self.relocate(st, hold, cfg);
            tracing::debug!(start = k, moved, "relocation sweep");
            if moved == 0 {
                break;
            }
            if has_angles {
                self.update_rotations(st, cfg, true);
            }
            let lm = self.levenberg_marquardt(st, hold, cfg);
            final_cost = lm.1;
            report.lm_iterations += lm.2;
            report.refinement = lm.3.or(report.refinement);
        }
        if has_angles && st.rot.iter().zip(&st.placed).any(|(r, &p)| p && r.is_none()) {
            self.update_rotations(st, cfg, true);
            final_cost = self.cost(st, hold, cfg);
        }
        final_cost
    }

    /// Local cost of node `i` at position `p`: its ranges and the bearings its neighbours
    /// (with known rotations) measured of it. Its own bearings are left out: if the node is
    /// misplaced its rotation is suspect too, and it is re-estimated after a move.
    fn node_cost(&self, st: &State, adj: &[Vec<usize>], i: usize, p: &Vec3, cfg: &SolverConfig) -> f64 {
        let mut c = 0.0;
        for &k in &adj[i] {
            let e = &self.net.edges[k];
            let j = e.other(i);
            if !st.placed[j] {
                continue;
            }
            let d = (p - st.x[j]).norm();
            c += cfg.robust.range((d - e.range_m) / e.range_std_m, cfg.robust_delta, cfg.one_sided(e)).0;
            if cfg.range_only {
                continue;
            }
            if let (Some(b), Some(r)) = (e.bearing_from(j), st.rot[j]) {
                let u = (p - st.x[j]) / d.max(1e-9);
                c += cfg.robust.cost(((u - r * b.u_body) / b.std_rad).norm(), cfg.robust_delta);
            }
        }
        c
    }

    /// Moves grossly misplaced nodes: for each free node, candidate positions on the range
    /// sphere of each placed neighbour (26 directions) and the points the neighbours' bearings
    /// imply, each polished by a few Gauss–Newton steps on the node's local cost; the node moves
    /// when the best candidate cuts its local cost by more than half. Returns how many moved.
    fn relocate(&self, st: &mut State, hold: &[bool], cfg: &SolverConfig) -> usize {
        let n = self.net.node_count();
        let adj = &self.adj;
        let mut dirs: Vec<Vec3> = Vec::with_capacity(26);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if (dx, dy, dz) != (0, 0, 0) {
                        dirs.push(Vec3::new(dx as f64, dy as f64, dz as f64).normalize());
                    }
                }
            }
        }
        let mut moved = 0;
        for i in 0..n {
            if !st.placed[i] || hold[i] || adj[i].len() < 2 {
                continue;
            }
            let current = self.node_cost(st, adj, i, &st.x[i], cfg);
            let mut cands: Vec<Vec3> = Vec::new();
            for &k in &adj[i] {
                let e = &self.net.edges[k];
                let j = e.other(i);
                if !st.placed[j] {
                    continue;
                }
                if let (Some(b), Some(r)) = (e.bearing_from(j), st.rot[j]) {
                    cands.push(st.x[j] + r * b.u_body * e.range_m);
                }
                cands.extend(dirs.iter().map(|d| st.x[j] + d * e.range_m));
            }
            let mut best = (current, st.x[i]);
            for c0 in cands {
                let p = self.polish(st, adj, i, c0, cfg);
                let v = self.node_cost(st, adj, i, &p, cfg);
                if v < best.0 {
                    best = (v, p);
                }
            }
            if best.0 < 0.5 * current && (best.1 - st.x[i]).norm() > 1e-6 {
                st.x[i] = best.1;
                if !cfg.range_only {
                    st.rot[i] = None; // re-estimated from its bearings
                }
                moved += 1;
            }
        }
        moved
    }

    /// A few damped Gauss–Newton steps on one node's position (ranges only, then the cost
    /// decides between candidates).
    fn polish(&self, st: &State, adj: &[Vec<usize>], i: usize, mut p: Vec3, cfg: &SolverConfig) -> Vec3 {
        for _ in 0..8 {
            let mut h = Mat3::identity() * 1e-6;
            let mut g = Vec3::zeros();
            for &k in &adj[i] {
                let e = &self.net.edges[k];
                let j = e.other(i);
                if !st.placed[j] {
                    continue;
                }
                let v = p - st.x[j];
                let d = v.norm().max(1e-9);
                let u = v / d;
                let res = (d - e.range_m) / e.range_std_m;
                let w = cfg.robust.range(res, cfg.robust_delta, cfg.one_sided(e)).1 / e.range_std_m.powi(2);
                h += w * u * u.transpose();
                g += w * u * (d - e.range_m);
            }
            let Some(hi) = (h + Mat3::identity() * (1e-3 * h.trace())).try_inverse() else { break };
            let step = hi * g;
            p -= step;
            if step.norm() < 1e-6 {
                break;
            }
        }
        p
    }

    /// Wahba update of every node's rotation from its own bearings at the current positions.
    fn update_rotations(&self, st: &mut State, cfg: &SolverConfig, only_missing: bool) {
        let n = self.net.node_count();
        let mut pairs: Vec<Vec<BearingPair>> = vec![Vec::new(); n];
        for e in &self.net.edges {
            for (i, j, b) in [(e.a, e.b, e.bearing_ab), (e.b, e.a, e.bearing_ba)] {
                let Some(b) = b else { continue };
                if !st.placed[i] || !st.placed[j] {
                    continue;
                }
                let d = (st.x[j] - st.x[i]).normalize();
                pairs[i].push(BearingPair { u_body: b.u_body, d_world: d, weight: 1.0 / b.std_rad.powi(2) });
            }
        }
        for i in 0..n {
            if pairs[i].is_empty() || (only_missing && st.rot[i].is_some()) {
                continue;
            }
            let lev = self.net.attitude.contains_key(&i).then(|| self.net.leveling(i));
            // two robust passes: reweight bearings by their residual
            let mut r = wahba(&pairs[i], lev.as_ref());
            for _ in 0..2 {
                let Some(cur) = r else { break };
                let reweighted: Vec<BearingPair> = pairs[i]
                    .iter()
                    .map(|p| {
                        let s = (cur * p.u_body - p.d_world).norm() * p.weight.sqrt();
                        BearingPair {
                            weight: p.weight * RobustKernel::Huber.weight(s, cfg.robust_delta.max(1.0)),
                            ..*p
                        }
                    })
                    .collect();
                r = wahba(&reweighted, lev.as_ref());
            }
            if r.is_some() {
                st.rot[i] = r;
            }
        }
    }

    /// Per-node 1-sigma 3D uncertainty √tr Σᵢᵢ (rotations marginalised).
    fn uncertainty(&self, st: &State, hold: &[bool], cfg: &SolverConfig) -> Vec<Option<f64>> {
        let n = self.net.node_count();
        let lay = self.layout(st, hold);
        let nv = lay.nv;
        let mut out = vec![None; n];
        for i in 0..n {
            if hold[i] && st.placed[i] {
                out[i] = Some(self.net.anchors.get(&i).map_or(0.0, |a| a.std_m));
            }
        }
        if nv == 0 {
            return out;
        }
        let mut acc = Accum::new(nv, n, self.net.edges.len());
        self.assemble(st, &lay, cfg, Some(&mut acc));
        let exact = nv / 3 <= cfg.exact_std_max_nodes;
        if exact {
            let mut h = acc.h.clone();
            for v in 0..nv {
                h.add(v, v, 1e-12);
            }
            if let Ok(ch) = h.factor() {
                let cols: Vec<usize> =
                    (0..n).filter(|&i| lay.pos[i] != usize::MAX).flat_map(|i| lay.pos[i]..lay.pos[i] + 3).collect();
                let mut var = vec![0.0; nv];
                for chunk in cols.chunks(64) {
                    let rhs: Vec<Vec<f64>> = chunk
                        .iter()
                        .map(|&c| {
                            let mut e = vec![0.0; nv];
                            e[c] = 1.0;
                            e
                        })
                        .collect();
                    for (k, col) in ch.solve_many(&rhs).into_iter().enumerate() {
                        var[chunk[k]] = col[chunk[k]];
                    }
                }
                for i in 0..n {
                    if lay.pos[i] != usize::MAX {
                        let s = lay.pos[i];
                        let t = var[s] + var[s + 1] + var[s + 2];
                        out[i] = (t.is_finite() && t >= 0.0).then(|| t.sqrt());
                    }
                }
                return out;
            }
        }
        for i in 0..n {
            if lay.pos[i] != usize::MAX {
                out[i] = acc.pos_blocks[i].try_inverse().map(|c| c.trace().max(0.0).sqrt());
            }
        }
        out
    }
}

/// Pose records for a solution, stamped `t`.
pub fn pose_records(net: &Network, sol: &Solution, t: f64) -> Vec<crate::format::PoseRecord> {
    sol.poses
        .iter()
        .map(|p| {
            let (yaw, pitch, roll) = match (p.rotation, p.roll_pitch) {
                (Some(r), _) => {
                    let (y, pi, ro) = crate::geometry::ypr_from_rotation(&r);
                    (Some(y), Some(pi), Some(ro))
                }
                (None, Some((r, pi))) => (None, Some(pi), Some(r)),
                (None, None) => (None, None, None),
            };
            crate::format::PoseRecord {
                t,
                id: net.ids[p.node].clone(),
                x: p.position.x,
                y: p.position.y,
                z: p.position.z,
                roll_rad: roll,
                pitch_rad: pitch,
                yaw_rad: yaw,
                std_m: p.std_m.filter(|s| s.is_finite()),
                subgraph: format!("g{}", p.subgraph),
                anchored: p.anchored,
            }
        })
        .collect()
}

/// The fixed context of one incremental initialisation: the graph and its bearing equations.
#[derive(Clone, Copy)]
struct Growth<'a> {
    net: &'a Network,
    adj: &'a [Vec<usize>],
    eqs: &'a [LinEq],
    eqs_of: &'a [Vec<usize>],
    unit_of: &'a [usize],
}

/// What the incremental initialisation has placed so far.
#[derive(Clone, Copy)]
struct Placed<'a> {
    x: &'a [Vec3],
    placed: &'a [bool],
    /// Yaw of each unit's frame.
    theta: &'a [f64],
    /// Whether each unit's yaw is known (its bearings usable).
    yaw_known: &'a [bool],
}

/// One bearing equation `xⱼ − xᵢ = r · Rz(θ_unit(i)) · v` (v in the measuring unit's frame).
struct LinEq {
    i: usize,
    j: usize,
    v: Vec3,
    r: f64,
    std: f64,
}

/// Solves one unit's node positions (and its yaw, when `with_rot`) against the placed nodes.
/// Returns positions in `nodes` order, the unit yaw, and whether the result passed the checks.
fn solve_unit(
    g: &Growth,
    nodes: &[usize],
    unit: usize,
    with_rot: bool,
    p: &Placed,
    hold: Option<usize>,
) -> Option<(Vec<Vec3>, f64, bool)> {
    let Growth { eqs, eqs_of, unit_of, .. } = *g;
    let Placed { x, placed, theta, yaw_known: unit_rot } = *p;
    let mut slot: HashMap<usize, usize> = HashMap::new();
    let mut nv = 0;
    for &i in nodes {
        if Some(i) != hold {
            slot.insert(i, nv);
            nv += 3;
        }
    }
    let rot_var = if with_rot {
        nv += 2;
        Some(nv - 2)
    } else {
        None
    };
    // equations inside the unit or between it and placed nodes
    let mut mine: Vec<usize> = nodes.iter().flat_map(|&i| eqs_of[i].iter().copied()).collect();
    mine.sort_unstable();
    mine.dedup();
    mine.retain(|&k| {
        let q = &eqs[k];
        let ok = |v: usize| unit_of[v] == unit || placed[v];
        // a placed measuring node must have a known yaw
        ok(q.i) && ok(q.j) && (unit_of[q.i] == unit || unit_rot[unit_of[q.i]])
    });
    if mine.is_empty() && nodes.len() > 1 {
        return None;
    }
    if hold.is_none() {
        // rigidity of the unit against the placed set (yaw + translation + scale)
        let own_links = mine.iter().filter(|&&k| unit_of[eqs[k].i] == unit && unit_of[eqs[k].j] != unit).count();
        let mut incoming: Vec<usize> = mine.iter().filter(|&&k| unit_of[eqs[k].i] != unit).map(|&k| eqs[k].j).collect();
        incoming.sort_unstable();
        incoming.dedup();
        let rigid = if with_rot {
            own_links >= 2 || (own_links >= 1 && !incoming.is_empty()) || incoming.len() >= 2
        } else {
            !incoming.is_empty()
        };
        if !rigid {
            return Some((Vec::new(), 0.0, false));
        }
    }
    let known = |v: usize| -> Vec3 {
        if Some(v) == hold {
            Vec3::zeros()
        } else {
            x[v]
        }
    };
    let mut w = vec![1.0; mine.len()];
    let mut ab = (1.0f64, 0.0f64);
    let mut sol = vec![0.0; nv];
    for pass in 0..6 {
        let mut h = SymmetricBuilder::new(nv);
        let mut g = vec![0.0; nv];
        let mut prior = 0.0;
        for (kk, &k) in mine.iter().enumerate() {
            let q = &eqs[k];
            let wk = w[kk] / (q.std * q.std);
            prior += q.r * q.r * wk;
            // measuring unit's rotation: unknown for our unit, known (θ) for a placed one
            let own = unit_of[q.i] == unit;
            let (c, s_) = if own { (1.0, 0.0) } else { (theta[unit_of[q.i]].cos(), theta[unit_of[q.i]].sin()) };
            for d in 0..3 {
                let mut terms: Vec<(usize, f64)> = Vec::with_capacity(4);
                let mut rhs = 0.0;
                for (node, sign) in [(q.j, 1.0), (q.i, -1.0)] {
                    match slot.get(&node) {
                        Some(&sv) => terms.push((sv + d, sign)),
                        None => rhs -= sign * known(node)[d],
                    }
                }
                let (ca, cb) = match d {
                    0 => (q.v.x, -q.v.y),
                    1 => (q.v.y, q.v.x),
                    _ => (0.0, 0.0),
                };
                if d == 2 {
                    rhs += q.r * q.v.z;
                } else if let (true, Some(rv)) = (own, rot_var) {
                    terms.push((rv, -q.r * ca));
                    terms.push((rv + 1, -q.r * cb));
                } else {
                    rhs += q.r * (c * ca + s_ * cb);
                }
                for (ta, &(va, cva)) in terms.iter().enumerate() {
                    g[va] += wk * cva * rhs;
                    for &(vb, cvb) in &terms[..=ta] {
                        h.add(va, vb, wk * cva * cvb);
                    }
                }
            }
        }
        if let Some(rv) = rot_var {
            // keep (cos, sin) near unit length once a direction is known
            let pw = if pass == 0 { 1e-6 } else { 0.5 * prior / mine.len().max(1) as f64 };
            let norm = ab.0.hypot(ab.1).max(1e-12);
            h.add(rv, rv, pw);
            h.add(rv + 1, rv + 1, pw);
            g[rv] += pw * ab.0 / norm;
            g[rv + 1] += pw * ab.1 / norm;
        }
        for v in 0..nv {
            h.add(v, v, 1e-9);
        }
        sol = h.factor().ok()?.solve(&g);
        if let Some(rv) = rot_var {
            ab = (sol[rv], sol[rv + 1]);
        }
        let pos = |v: usize| -> Vec3 {
            match slot.get(&v) {
                Some(&sv) => Vec3::new(sol[sv], sol[sv + 1], sol[sv + 2]),
                None => known(v),
            }
        };
        let th_own = ab.1.atan2(ab.0);
        let resid: Vec<f64> = mine
            .iter()
            .map(|&k| {
                let q = &eqs[k];
                let th = if unit_of[q.i] == unit { th_own } else { theta[unit_of[q.i]] };
                ((pos(q.j) - pos(q.i)) - rot_z(th) * q.v * q.r).norm() / q.std
            })
            .collect();
        let scale = (1.4826 * crate::eval::median(&resid)).max(1.0);
        for (kk, s) in resid.iter().enumerate() {
            w[kk] = 1.0 / (1.0 + (s / (2.5 * scale)).powi(2));
        }
    }
    let pos: Vec<Vec3> = nodes
        .iter()
        .map(|&v| match slot.get(&v) {
            Some(&sv) => Vec3::new(sol[sv], sol[sv + 1], sol[sv + 2]),
            None => known(v),
        })
        .collect();
    let norm = ab.0.hypot(ab.1);
    let ok = !with_rot || (0.7..1.4).contains(&norm);
    let finite = pos.iter().all(|p| p.iter().all(|c| c.is_finite()));
    Some((pos, ab.1.atan2(ab.0), ok && finite))
}

/// The ranges from a unit's nodes to placed nodes outside it: `(index in nodes, placed
/// neighbour's position, range, σ)`.
fn ranges_to_placed(g: &Growth, nodes: &[usize], unit: usize, p: &Placed) -> Vec<(usize, Vec3, f64, f64)> {
    let Growth { net, adj, unit_of, .. } = *g;
    let Placed { x, placed, .. } = *p;
    nodes
        .iter()
        .enumerate()
        .flat_map(|(m, &i)| adj[i].iter().map(move |&k| (m, i, &net.edges[k])))
        .filter(|(_, i, e)| placed[e.other(*i)] && unit_of[e.other(*i)] != unit)
        .map(|(m, i, e)| (m, x[e.other(i)], e.range_m, e.range_std_m))
        .collect()
}

/// Registers a multi-node unit with no bearing link by its ranges to placed nodes: its shape
/// (from its internal bearing equations, yaw 0) is rotated by θ and translated by c, and for
/// each θ on a 10° grid (then 1° around the best) c is a multilateration from the virtual
/// anchors `pⱼ − Rz(θ) wₘ`. Needs ≥ 4 ranges from ≥ 2 of its nodes; refuses an ambiguous θ
/// or a poor fit.
fn register_unit_by_ranges(g: &Growth, nodes: &[usize], unit: usize, p: &Placed) -> Option<(Vec<Vec3>, f64)> {
    let Placed { x, placed, theta, .. } = *p;
    let none = vec![false; placed.len()];
    let all = vec![true; theta.len()];
    let shape =
        solve_unit(g, nodes, unit, false, &Placed { x, placed: &none, theta, yaw_known: &all }, Some(nodes[0]))?.0;
    let ranges = ranges_to_placed(g, nodes, unit, p);
    let mut distinct: Vec<usize> = ranges.iter().map(|r| r.0).collect();
    distinct.sort_unstable();
    distinct.dedup();
    if ranges.len() < 4 || distinct.len() < 2 {
        return None;
    }
    let fit = |th: f64| -> (Vec3, f64) {
        let r = rot_z(th);
        let virt: Vec<(Vec3, f64, f64)> = ranges.iter().map(|(m, p, d, s)| (p - r * shape[*m], *d, *s)).collect();
        multilaterate(&virt)
    };
    let coarse: Vec<(f64, Vec3, f64)> = (0..36)
        .map(|k| {
            let th = (10.0 * k as f64).to_radians();
            let (c, rms) = fit(th);
            (th, c, rms)
        })
        .collect();
    let best_k = (0..36).min_by(|&a, &b| coarse[a].2.total_cmp(&coarse[b].2))?;
    let rival = (0..36)
        .filter(|&k| {
            let dk = (k as i64 - best_k as i64).rem_euclid(36).min((best_k as i64 - k as i64).rem_euclid(36));
            dk >= 3 && coarse[k].2 <= coarse[(k + 35) % 36].2 && coarse[k].2 <= coarse[(k + 1) % 36].2
        })
        .map(|k| coarse[k].2)
        .fold(f64::INFINITY, f64::min);
    let mut best = coarse[best_k];
    for d in -9..=9 {
        let th = best.0 + (d as f64).to_radians();
        let (c, rms) = fit(th);
        if rms < best.2 {
            best = (th, c, rms);
        }
    }
    // whitened RMS: both the fit and its margin over the rival must be convincing
    if best.2 > 3.0 || rival.powi(2) < 2.0 * best.2.powi(2) + 1.0 {
        return None;
    }
    let r = rot_z(best.0);
    Some((shape.iter().map(|w| best.1 + r * w).collect(), best.0))
}

/// Gauss–Newton multilateration from `(neighbour position, range, σ)`: starts at the
/// weighted centroid offset up and down (the mirror ambiguity of near-planar neighbours) and
/// sideways; returns the best position and its RMS whitened residual.
pub(crate) fn multilaterate(nb: &[(Vec3, f64, f64)]) -> (Vec3, f64) {
    let c = nb.iter().map(|p| p.0).sum::<Vec3>() / nb.len().max(1) as f64;
    let spread = nb.iter().map(|p| p.1).sum::<f64>() / nb.len().max(1) as f64;
    let mut best = (c, f64::INFINITY);
    for off in
        [Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 0.0, -1.0), Vec3::new(1.0, 0.0, 0.2), Vec3::new(-0.5, 0.8, -0.2)]
    {
        let mut x = c + off * (0.5 * spread);
        for _ in 0..30 {
            let mut h = Mat3::identity() * 1e-9;
            let mut g = Vec3::zeros();
            for (p, r, s) in nb {
                let v = x - p;
                let d = v.norm().max(1e-9);
                let u = v / d;
                let w = 1.0 / (s * s);
                h += w * u * u.transpose();
                g += w * u * (d - r);
            }
            let Some(hi) = (h + Mat3::identity() * (1e-6 * h.trace())).try_inverse() else { break };
            let step = hi * g;
            x -= step;
            if step.norm() < 1e-7 {
                break;
            }
        }
        let rms = (nb.iter().map(|(p, r, s)| (((x - p).norm() - r) / s).powi(2)).sum::<f64>() / nb.len().max(1) as f64)
            .sqrt();
        if rms < best.1 {
            best = (x, rms);
        }
    }
    best
}

/// Variable layout of the joint refinement.
struct Layout {
    pos: Vec<usize>,
    rot: Vec<usize>,
    rot_full: Vec<bool>,
    nv: usize,
}

/// A Jacobian block: rows × `cols` entries at columns `start..start+cols`.
struct JBlock {
    start: usize,
    cols: usize,
    node: Option<usize>,
    j: Mat3,
}

impl JBlock {
    fn row(start: usize, node: Option<usize>, v: &Vec3) -> Self {
        let mut j = Mat3::zeros();
        j.set_row(0, &v.transpose());
        Self { start, cols: 3, node, j }
    }
    fn mat(start: usize, node: Option<usize>, m: &Mat3, cols: usize) -> Self {
        Self { start, cols, node, j: *m }
    }
}

/// Normal-equation accumulator.
struct Accum {
    h: SymmetricBuilder,
    g: Vec<f64>,
    diag: Vec<f64>,
    pos_blocks: Vec<Mat3>,
}

impl Accum {
    fn new(nv: usize, nodes: usize, edges: usize) -> Self {
        Self {
            h: SymmetricBuilder::with_capacity(nv, edges * 60),
            g: vec![0.0; nv],
            diag: vec![0.0; nv],
            pos_blocks: vec![Mat3::zeros(); nodes],
        }
    }
    /// Adds `w · JᵀJ` and `w · Jᵀe` for one residual of `rows` rows.
    fn add(&mut self, blocks: &[JBlock], e: &[f64; 3], rows: usize, w: f64) {
        for (ia, a) in blocks.iter().enumerate() {
            for c in 0..a.cols {
                let mut gv = 0.0;
                for r in 0..rows {
                    gv += a.j[(r, c)] * e[r];
                }
                self.g[a.start + c] += w * gv;
            }
            for b in &blocks[..=ia] {
                for ca in 0..a.cols {
                    let cb_max = if std::ptr::eq(a, b) { ca + 1 } else { b.cols };
                    for cb in 0..cb_max {
                        let mut v = 0.0;
                        for r in 0..rows {
                            v += a.j[(r, ca)] * b.j[(r, cb)];
                        }
                        // always added, zero or not: a stable pattern lets LM reuse the symbolic
                        // factorisation
                        self.h.add(a.start + ca, b.start + cb, w * v);
                        if std::ptr::eq(a, b) && ca == cb {
                            self.diag[a.start + ca] += w * v;
                        }
                    }
                }
            }
            if let Some(node) = a.node {
                if a.cols == 3 {
                    let jt = a.j.rows(0, rows).into_owned();
                    self.pos_blocks[node] += w * jt.transpose() * jt;
                }
            }
        }
    }
}

/// Registers a rotation unit that has a single bearing link to the placed set: the link fixes
/// the unit up to its yaw θ about that link, `x_m(θ) = c + Rz(θ) w_m`, and a 1° grid search
/// over θ of the range residuals to placed nodes (at least two) picks the yaw.
fn register_by_ranges(
    g: &Growth,
    nodes: &[usize],
    unit: usize,
    p: &Placed,
    strict: bool,
    ambiguous: &mut bool,
) -> Option<(Vec<Vec3>, f64, bool)> {
    let Growth { eqs, eqs_of, unit_of, .. } = *g;
    let Placed { x, placed, theta, yaw_known: unit_rot } = *p;
    // unit shape in its own frame (yaw 0), first node at the origin
    let shape = if nodes.len() > 1 {
        let none = vec![false; placed.len()];
        solve_unit(g, nodes, unit, false, &Placed { x, placed: &none, theta, yaw_known: unit_rot }, Some(nodes[0]))?.0
    } else {
        vec![Vec3::zeros()]
    };
    let local: HashMap<usize, usize> = nodes.iter().enumerate().map(|(k, &i)| (i, k)).collect();
    // the single link
    let link = nodes.iter().flat_map(|&i| eqs_of[i].iter().copied()).find(|&k| {
        let q = &eqs[k];
        let inside = |v: usize| unit_of[v] == unit;
        (inside(q.i) && !inside(q.j) && placed[q.j])
            || (!inside(q.i) && placed[q.i] && unit_rot[unit_of[q.i]] && inside(q.j))
    })?;
    let q = &eqs[link];
    // x_m(θ) = c + Rz(θ) w_m
    let (c, w): (Vec3, Vec<Vec3>) = if unit_of[q.i] == unit {
        let k = local[&q.i];
        (x[q.j], shape.iter().map(|s| s - shape[k] - q.v * q.r).collect())
    } else {
        let k = local[&q.j];
        let pk = x[q.i] + rot_z(theta[unit_of[q.i]]) * q.v * q.r;
        (pk, shape.iter().map(|s| s - shape[k]).collect())
    };
    let ranges = ranges_to_placed(g, nodes, unit, p);
    if ranges.len() < 2 {
        return Some((Vec::new(), 0.0, false));
    }
    let cost = |th: f64| -> f64 {
        let r = rot_z(th);
        ranges.iter().map(|(m, p, d, s)| 1.0 / s.powi(2) * (((c + r * w[*m]) - p).norm() - d).powi(2)).sum()
    };
    let grid: Vec<f64> = (0..360).map(|step| cost((step as f64).to_radians())).collect();
    let mut best = (f64::INFINITY, 0.0);
    for (step, &v) in grid.iter().enumerate() {
        if v < best.0 {
            best = (v, (step as f64).to_radians());
        }
    }
    // refuse an ambiguous yaw: another local minimum (≥ 20° away) almost as good
    let best_step = (best.1.to_degrees().round() as usize) % 360;
    let rival = (0..360)
        .filter(|&k| {
            let far =
                (k as i64 - best_step as i64).rem_euclid(360).min((best_step as i64 - k as i64).rem_euclid(360)) >= 20;
            far && grid[k] <= grid[(k + 359) % 360] && grid[k] <= grid[(k + 1) % 360]
        })
        .map(|k| grid[k])
        .fold(f64::INFINITY, f64::min);
    if strict && rival < 2.0 * best.0 + 1.0 {
        *ambiguous = true;
        return Some((Vec::new(), 0.0, false));
    }
    // golden-section refinement within ±1°
    let (mut lo, mut hi) = (best.1 - 1f64.to_radians(), best.1 + 1f64.to_radians());
    for _ in 0..30 {
        let m1 = lo + 0.382 * (hi - lo);
        let m2 = lo + 0.618 * (hi - lo);
        if cost(m1) < cost(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    let th = 0.5 * (lo + hi);
    let r = rot_z(th);
    Some((w.iter().map(|wm| c + r * wm).collect(), th, true))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{simulate, SimConfig};

    fn clean(preset: &str) -> SimConfig {
        SimConfig {
            los_range_std_m: 1e-4,
            aoa_std_deg: 1e-4,
            packet_loss: 0.0,
            imu_std_deg: 0.0,
            roll_pitch_std_deg: 0.0,
            wrong_angle_pin_std_deg: 0.0,
            nlos_bias_mean_m: 1e-9,
            nlos_range_std_m: 1e-4,
            nlos_aoa_std_deg: 1e-4,
            ..SimConfig::preset(preset).unwrap()
        }
    }

    /// Max error of the placed nodes after rigid alignment, and how many were placed.
    fn init_error(cfg: &SimConfig) -> (f64, usize) {
        let sc = simulate(cfg).unwrap();
        let d = MeasurementDefaults { fov_tolerance_deg: 0.5, ..Default::default() };
        let net = Network::from_records(&sc.records, &d);
        let lp = LocalProblem::new(&net, &(0..net.node_count()).collect::<Vec<_>>());
        let cl = yaw_clusters(&lp.net);
        let st = lp.init_linear(&cl, 0, true).unwrap();
        let idx: Vec<usize> = (0..net.node_count()).filter(|&i| st.placed[i]).collect();
        let truth_of = |i: usize| sc.positions[sc.ids.iter().position(|s| *s == net.ids[i]).unwrap()];
        let from: Vec<Vec3> = idx.iter().map(|&i| st.x[i]).collect();
        let to: Vec<Vec3> = idx.iter().map(|&i| truth_of(i)).collect();
        let m = crate::geometry::kabsch(&from, &to, None, false);
        let err = idx.iter().map(|&i| (m.apply(&st.x[i]) - truth_of(i)).norm()).fold(0.0, f64::max);
        (err, idx.len())
    }

    #[test]
    fn linear_init_is_exact_without_noise() {
        for preset in ["room", "field50", "building"] {
            let (err, placed) = init_error(&clean(preset));
            assert!(placed >= 3, "{preset}: placed {placed}");
            assert!(err < 1e-2, "{preset}: max init error {err} m over {placed} nodes");
        }
    }

    /// The assembled gradient equals the numerical gradient of the cost (robust kernel off),
    /// for positions, yaw-only and full SO(3) rotation variables.
    #[test]
    fn jacobians_match_numerical_differentiation() {
        let mut cfg = SimConfig::preset("room").unwrap();
        cfg.imu_fraction = 0.5;
        cfg.seed = 4;
        let sc = simulate(&cfg).unwrap();
        let net =
            Network::from_records(&sc.records, &MeasurementDefaults { filter_angles: false, ..Default::default() });
        let lp = LocalProblem::new(&net, &(0..net.node_count()).collect::<Vec<_>>());
        let scfg = SolverConfig { robust: RobustKernel::None, ..Default::default() };
        // a state near (not at) the truth
        let n = net.node_count();
        let mut st = State {
            x: (0..n).map(|i| sc.positions[i] + Vec3::new(0.1 * i as f64, -0.05, 0.07)).collect(),
            rot: sc.rotations.iter().map(|r| Some(rot_z(0.05) * r)).collect(),
            placed: vec![true; n],
        };
        let mut hold = vec![false; n];
        hold[0] = true;
        let lay = lp.layout(&st, &hold);
        assert!(
            lay.rot_full.iter().any(|&f| f) && lay.rot.iter().zip(&lay.rot_full).any(|(&r, &f)| r != usize::MAX && !f)
        );
        let mut acc = Accum::new(lay.nv, n, net.edges.len());
        lp.assemble(&st, &lay, &scfg, Some(&mut acc));
        let h = 1e-6;
        for v in 0..lay.nv {
            let mut step = vec![0.0; lay.nv];
            step[v] = h;
            let mut plus = State { x: st.x.clone(), rot: st.rot.clone(), placed: st.placed.clone() };
            lp.apply_step(&mut plus, &lay, &step);
            step[v] = -h;
            lp.apply_step(&mut st, &lay, &step);
            let num = (lp.assemble(&plus, &lay, &scfg, None) - lp.assemble(&st, &lay, &scfg, None)) / (2.0 * h);
            step[v] = h;
            lp.apply_step(&mut st, &lay, &step);
            let ana = acc.g[v];
            assert!((num - ana).abs() <= 1e-4 * (1.0 + ana.abs()), "variable {v}: numerical {num} vs analytic {ana}");
        }
    }

    fn range(from: &str, to: &str, r: f64) -> crate::format::Record {
        crate::format::Record::Range(crate::format::RangeRecord {
            t: 0.0,
            from: from.into(),
            to: to.into(),
            range_m: r,
            range_std_m: Some(0.01),
            azimuth_rad: None,
            elevation_rad: None,
            angle_std_rad: None,
            los: None,
        })
    }

    /// Two separate triangles-plus and a lone node: two subgraphs, each localised in its own
    /// frame; the lone node and a node with two ranges are reported, never put at the origin.
    #[test]
    fn disconnected_graphs_are_reported() {
        let sq = |p: &str| {
            let v = [(0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0)];
            let mut recs = Vec::new();
            for i in 0..4 {
                for j in i + 1..4 {
                    let d = f64::hypot(v[i].0 - v[j].0, v[i].1 - v[j].1);
                    recs.push(range(&format!("{p}{i}"), &format!("{p}{j}"), d));
                }
            }
            recs
        };
        let mut recs = sq("a");
        recs.extend(sq("b"));
        recs.push(range("a0", "c", 2.0)); // c: one range only
        recs.push(range("a1", "c", 3.0));
        recs.push(crate::format::Record::Attitude(crate::format::AttitudeRecord {
            t: 0.0,
            node: "lonely".into(),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: None,
        }));
        let net = Network::from_records(&recs, &MeasurementDefaults::default());
        let sol = solve(&net, &SolverConfig { range_only: true, ..Default::default() }, &mut Quiet);
        assert_eq!(sol.report.components.len(), 2);
        assert_eq!(sol.poses.len(), 8);
        let why: HashMap<&str, &UnplacedReason> =
            sol.report.unplaced.iter().map(|(i, w)| (net.ids[*i].as_str(), w)).collect();
        assert_eq!(why["lonely"], &UnplacedReason::NoUsableEdge);
        assert_eq!(why["c"], &UnplacedReason::Underdetermined { ranges: 2 });
        let subgraphs: std::collections::BTreeSet<usize> = sol.poses.iter().map(|p| p.subgraph).collect();
        assert_eq!(subgraphs.len(), 2);
    }

    /// The report says how the refinement ended, on both paths (a 12-node room: the
    /// small-network solver; a 400-node city: the large-network path): converged with the
    /// defaults; at the cap, with how far its last step still moved the median node, when one
    /// or two iterations are all it gets and no relocation or repair extends them.
    #[test]
    fn the_report_says_whether_the_refinement_converged() {
        let room =
            SimConfig { nodes: 12, max_neighbors: 11, radio_range_m: 50.0, ..SimConfig::preset("room").unwrap() };
        let mut capped =
            SolverConfig { max_iterations: 1, screen_iterations: 1, relocation_sweeps: 0, ..Default::default() };
        capped.large.iterations = 2;
        capped.large.repair_basins = false;
        for (sim, cap) in [(room, 1), (crate::scale::city(400, 6, 5).unwrap(), 2)] {
            let sc = simulate(&sim).unwrap();
            let net = Network::from_records(&sc.records, &MeasurementDefaults::default());
            let end = |cfg: &SolverConfig| {
                let sol = solve(&net, cfg, &mut Quiet);
                sol.report.components.iter().max_by_key(|c| c.nodes).and_then(|c| c.refinement)
            };
            assert_eq!(end(&SolverConfig::default()), Some(RefinementEnd::Converged), "{} nodes", sim.nodes);
            match end(&capped) {
                Some(RefinementEnd::IterationCap { iterations, median_step_m }) if iterations == cap => {
                    assert!(median_step_m > 0.0 && median_step_m.is_finite(), "{median_step_m}")
                }
                other => panic!("{} nodes, {cap} iteration(s) allowed, ended {other:?}", sim.nodes),
            }
        }
    }

    /// Orientation recovery: with IMU roll/pitch the solver's yaw matches the truth.
    #[test]
    fn recovers_orientation_on_a_small_network() {
        let cfg = SimConfig { nodes: 12, max_neighbors: 11, radio_range_m: 50.0, ..SimConfig::preset("room").unwrap() };
        let sc = simulate(&cfg).unwrap();
        let net = Network::from_records(&sc.records, &MeasurementDefaults::default());
        let sol = solve(&net, &SolverConfig::default(), &mut Quiet);
        let poses = pose_records(&net, &sol, 0.0);
        let truth: Vec<_> = sc
            .truth()
            .into_iter()
            .filter_map(|r| if let crate::format::Record::Truth(t) = r { Some(t) } else { None })
            .collect();
        let (s, _) = crate::eval::evaluate(&truth, &poses);
        assert!(s.yaw_nodes >= 8, "{s:?}");
        assert!(s.median_yaw_deg < 3.0, "{s:?}");
        assert!(s.median_3d_m < 0.3, "{s:?}");
    }

    #[test]
    fn nlos_bias_prior_lowers_the_building_error() {
        // the NLOS-heavy building (78 % of its links cross a wall or a slab): the biased
        // ranges, taken at face value, set the optimum; with the exponential bias prior they
        // only bound the distances from above
        let sc = simulate(&SimConfig { seed: 3, ..SimConfig::preset("building").unwrap() }).unwrap();
        let truth = sc.truth_poses();
        let net = Network::from_records(&sc.records, &MeasurementDefaults::default());
        let median = |cfg: &SolverConfig| {
            let sol = solve(&net, cfg, &mut Quiet);
            crate::eval::evaluate(&truth, &pose_records(&net, &sol, 0.0)).0.median_3d_m
        };
        let plain = median(&SolverConfig { nlos_bias_prior_m: 0.0, ..Default::default() });
        let prior = median(&SolverConfig::default());
        assert!(prior < 0.85 * plain, "median {prior:.2} m with the bias prior, {plain:.2} m without");
    }

    #[test]
    fn nlos_bias_prior_applies_only_where_nlos_is_common() {
        let cfg = SolverConfig { nlos_bias_prior_m: 1.0, ..Default::default() };
        let share_of = |preset: &str| {
            let sc = simulate(&SimConfig::preset(preset).unwrap()).unwrap();
            let net = Network::from_records(&sc.records, &cfg.measurement);
            let flagged = net.edges.iter().filter(|e| e.los == Some(false)).count() as f64 / net.edges.len() as f64;
            (flagged, cfg.for_network(&net).nlos_bias_prior_m)
        };
        // the building: most links cross a wall or a slab; campus: 10 % of its links NLOS, and
        // wrong flags (the radios' 90 %) on about as many LOS links
        let (building, on) = share_of("building");
        let (campus, off) = share_of("campus");
        assert!(building > 0.6 && on == 1.0, "building: {building:.2} flagged, prior {on}");
        assert!(campus < 0.35 && off == 0.0, "campus: {campus:.2} flagged, prior {off}");
    }

    #[test]
    fn repeated_solves_are_bit_identical() {
        let sc = simulate(&SimConfig::preset("field50").unwrap()).unwrap();
        let net = Network::from_records(&sc.records, &MeasurementDefaults::default());
        let a = solve(&net, &SolverConfig::default(), &mut Quiet);
        let b = solve(&net, &SolverConfig::default(), &mut Quiet);
        assert_eq!(a.poses, b.poses);
    }
}
