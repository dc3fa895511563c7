//! The joint path: each rigid subgraph (or connected component) of a network on its own, every
//! node's full rotation solved with the positions, and a search over starts.
//!
//! **Pipeline per subgraph.**
//! 1. [`crate::solve::orientation::yaw_clusters`]: relative yaws from reciprocal angles.
//! 2. Linear initialisation ([`linear`]), no random restarts: every usable bearing gives
//!    `xⱼ − xᵢ = r̂ · Rz(θ_c) · vᵢⱼ` with `vᵢⱼ` the bearing in its cluster's frame and `(cos θ_c,
//!    sin θ_c)` one unknown 2-vector per cluster, so the system is linear in positions and
//!    cluster rotations. Solved by sparse Cholesky with three Huber IRLS passes; clusters the
//!    system leaves ambiguous are grown in one at a time ([`growth`]).
//! 3. Nodes the angle equations do not reach are placed by multilateration from placed
//!    neighbours (≥ 3 ranges, [`ranges`]), else reported as underdetermined — never put at the
//!    origin.
//! 4. Refinement ([`lm`]): sparse Levenberg–Marquardt over positions (optional
//!    Huber/Pseudo-Huber kernel), alternating with per-node rotations by Wahba's problem
//!    ([`rotations`]; block coordinate descent on the joint objective), then per-node
//!    relocation of grossly misplaced nodes ([`relocate`]). Work per iteration is linear in the
//!    number of edges plus one sparse factorisation.
//! 5. Uncertainty ([`uncertainty`]): per-node `std_m = √tr Σᵢᵢ` from the Gauss–Newton
//!    information matrix (exact marginals up to `exact_std_max_nodes`, conditional blocks above).
//!
//! Several starts compete (seed clusters, a SMACOF range start where angles do not reach every
//! node, a caller's prior): each is screened by a few iterations and the cheapest refined fully.
//! Range-only baseline: weighted SMACOF ([`crate::solve::mds`]) with anchors held and random
//! starts, then the same LM with range residuals only.
//!
//! Gauge: hard anchors are fixed; without anchors the component's first node is held at its
//! initial position (origin) and the first cluster's yaw is 0. `anchored` is true when the
//! component has ≥ 3 anchors, or ≥ 2 with angle edges.

mod growth;
mod linear;
mod lm;
mod objective;
mod prelude;
mod problem;
mod ranges;
mod relocate;
mod rotations;
#[cfg(test)]
mod tests;
mod uncertainty;

use prelude::*;

/// The rigid subgraph of each node, when the config asks for them (range-only solves keep
/// connected components: without angles the translation-only model does not apply).
fn rigid_partition(net: &Network, cfg: &SolverConfig) -> Option<Vec<usize>> {
    (cfg.rigid_subgraphs && !cfg.range_only).then(|| {
        let hard: Vec<usize> = net.anchors.iter().filter(|(_, a)| a.std_m == 0.0).map(|(&i, _)| i).collect();
        crate::analysis::rigidity::decompose(net.node_count(), &crate::analysis::rigidity::rigid_edges(net), &hard)
            .subgraph_of
    })
}

/// Solves every rigid subgraph of `net` (its connected components when `rigid_subgraphs` is
/// off or the solve is range-only). `prior`: an earlier estimate (indexed like `net.ids`) and
/// whether it replaces the cold starts (warm) or joins them as one more candidate, in each
/// subgraph it covers at least half of.
pub fn solve(
    net: &Network,
    cfg: &SolverConfig,
    prior: Option<(&[Option<PriorPose>], bool)>,
    obs: &mut dyn StageObserver,
) -> Solution {
    let partition = rigid_partition(net, cfg);
    let partition = partition.as_deref();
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
fn known_anchor(net: &Network, i: usize, a: &crate::model::network::Anchor) -> NodePose {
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

impl LocalProblem {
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
        let soft = self.soft_anchors();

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
            // the ranges' own start competes too: angles can be wrong while placing every node
            if coverage < cfg.range_start_skip_fraction && n <= cfg.range_start_max_nodes {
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
                // gauge: hard anchors, else soft anchors' priors, else the first placed node
                let hold = gauge(&fixed, &st.placed, &soft);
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
        // the prior's frame is kept: hard anchors, else its first placed node hold the gauge,
        // soft anchors pull by their priors only. (Their priors alone, without a held node,
        // leave the measurement rounds' warm solves, whose carried estimates are priors of
        // σ ≥ 1.5 m, a fifth less accurate: 1.36 m against 1.15 m, `bench ablation`.)
        let hold = gauge(&self.hard_anchors(), &st.placed, &vec![false; st.placed.len()]);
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
}
