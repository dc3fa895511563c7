//! What a solve returns and reports: poses, per-component reports, how each refinement ended,
//! and the stages a caller may observe.

use crate::model::geometry::{Mat3, Vec3};
use serde::Serialize;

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
    pub(crate) fn median_step(step: &[f64], pos: &[usize]) -> f64 {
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
    /// Groups of nodes the large path's basin repair moved to a cheaper place.
    pub repaired_groups: usize,
    /// The subgraph's map is the solve from its mirror image ([`crate::solve::mirror`]).
    pub mirrored: bool,
    /// Its residuals over their σ ([`crate::solve::health`]).
    pub health: crate::solve::health::Health,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct SolveReport {
    pub nodes: usize,
    pub edges: usize,
    pub bearings_used: usize,
    /// What the bearing checks kept and dropped ([`crate::solve::bearings`]).
    pub bearings: crate::solve::bearings::BearingCounts,
    /// The NLOS model fitted to the first solve's residuals, where one was used
    /// ([`crate::solve::nlos`]).
    pub nlos: Option<crate::solve::nlos::NlosModel>,
    /// Tiles the largest component was solved by ([`crate::solve::tiles`]); 0: solved whole.
    pub tiles: usize,
    pub components: Vec<ComponentReport>,
    pub unplaced: Vec<(usize, UnplacedReason)>,
}

#[derive(Clone, Debug, Default)]
pub struct Solution {
    pub poses: Vec<NodePose>,
    pub report: SolveReport,
}

impl Solution {
    /// The solution as a warm start for a network of `nodes` nodes (indexed like its ids):
    /// each placed node's position and rotation, `None` for the rest.
    pub fn as_prior(&self, nodes: usize) -> Vec<Option<PriorPose>> {
        let mut prior = vec![None; nodes];
        for p in &self.poses {
            prior[p.node] = Some(PriorPose { position: p.position, rotation: p.rotation });
        }
        prior
    }

    /// Each subgraph's key, by which two solves of one network are matched: (its lowest node,
    /// its count of placed nodes), by subgraph id.
    pub(crate) fn subgraph_keys(&self) -> std::collections::HashMap<usize, (usize, usize)> {
        let mut k: std::collections::HashMap<usize, (usize, usize)> = std::collections::HashMap::new();
        for p in &self.poses {
            let e = k.entry(p.subgraph).or_insert((usize::MAX, 0));
            e.0 = e.0.min(p.node);
            e.1 += 1;
        }
        k
    }

    /// Keeps in this solve's reports what an earlier solve of the same subgraphs did to them
    /// (the groups its basin repair moved, its mirror image's win), for a solve that continues
    /// it.
    pub(crate) fn inherit(&mut self, earlier: &Solution) {
        let by_key: std::collections::HashMap<(usize, usize), usize> =
            earlier.subgraph_keys().into_iter().map(|(id, k)| (k, id)).collect();
        let keys = self.subgraph_keys();
        for c in &mut self.report.components {
            let Some(e) = keys.get(&c.id).and_then(|k| by_key.get(k)) else { continue };
            if let Some(before) = earlier.report.components.iter().find(|b| b.id == *e) {
                c.repaired_groups += before.repaired_groups;
                c.mirrored |= before.mirrored;
            }
        }
    }
}

/// A known earlier estimate of one node, for warm starts (previous round, stitched map).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PriorPose {
    pub position: Vec3,
    pub rotation: Option<Mat3>,
}

/// The incremental angle initialisation over a whole network (first seed cluster, ambiguous
/// yaws deferred), aligned to its anchors: the start of the large-network path. Per node the
/// position and rotation where it placed them.
/// Per node: position and rotation where a start placed them.
pub(crate) type StartPoses = (Vec<Option<Vec3>>, Vec<Option<Mat3>>);
