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
//!    references, else the incremental angle growth of [`crate::solve`].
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

mod costs;
mod frame;
mod heights;
mod prelude;
mod refine;
mod relocate;
mod repair;
mod start;
mod state;
mod system;
mod terms;
#[cfg(test)]
mod tests;

pub(crate) use state::components;
pub use system::Analysis;

use crate::solve::report::Quiet;
use frame::anchor_gauge;
use heights::level_heights;
use prelude::*;
use refine::{position_std, refine, Pass, Repair};
use repair::repair_pass;
use start::{grow, range_start};

/// Solves `net` on the levelled path (module docs), started from `prior` (indexed like
/// `net.ids`) when it places at least half of the nodes that have edges: no global start is
/// computed, what the prior misses is propagated, and the prior's frame is kept (anchors, else
/// its first node, hold the gauge). The refinement reuses and updates `analysis`, the last
/// one's symbolic factorisation where the pattern allows (see [`Analysis`]).
pub fn solve(
    net: &Network,
    cfg: &SolverConfig,
    prior: Option<&[Option<PriorPose>]>,
    obs: &mut dyn StageObserver,
    clock: &dyn Clock,
    analysis: &mut Analysis,
) -> Solution {
    let budget = Deadline::after(cfg.large.time_budget_s, clock);
    let n = net.node_count();
    let (comp, ncomp) = components(net);
    let bearings = bearing_obs(net, cfg);
    let leveling: Vec<Mat3> = (0..n).map(|i| net.leveling(i)).collect();

    obs.enter(Stage::Orientation);
    let clusters = yaw_clusters(net);
    obs.leave(Stage::Orientation);

    obs.enter(Stage::Init);
    let t_init = clock.now_s();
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
        _ => range_start(net, &comp, &bearings, &leveling, clock).or_else(|| crate::solve::joint::angle_growth(net)),
    };
    tracing::debug!(ms = clock.ms_since(t_init), "global start");
    obs.step("propagation", 1, 2, None);
    let mut est = grow(net, &clusters, &bearings, &leveling, &comp, ncomp, start);
    let anchored = anchor_gauge(net, &comp, ncomp, &mut est);
    if !follows_prior && cfg.large.heights_from_elevations {
        let t = clock.now_s();
        level_heights(net, cfg, (&bearings, &leveling), &mut est, clock);
        tracing::debug!(ms = clock.ms_since(t), "heights from the elevations");
    }
    tracing::debug!(ms = clock.ms_since(t_init) as u64, "start and propagation");
    obs.leave(Stage::Init);

    obs.enter(Stage::Refine);
    let (max_iterations, relocation) = if follows_prior {
        (cfg.large.warm_iterations, cfg.large.warm_relocation)
    } else {
        (cfg.large.iterations, true)
    };
    let repair = cfg.large.repair_basins && !follows_prior;
    // a repair's search solves a group's sub-network on the path its size calls for: the joint
    // path's multi-start, unless it is as large as `[large] min_nodes`
    let search_solve = |sub: &Network, sub_cfg: &SolverConfig| {
        let cfg = sub_cfg.for_network(sub);
        if cfg.takes_levelled_path(sub) {
            solve(sub, &cfg, None, &mut Quiet, clock, &mut Analysis::default())
        } else {
            crate::solve::joint::solve(sub, &cfg, None, &mut Quiet)
        }
    };
    let repaired = std::cell::Cell::new(0usize);
    let mut repair_pass_of_net = |est: &mut Estimate, failed: &mut [u8], search: bool| {
        let moved = repair_pass(net, cfg, (&bearings, &leveling), est, failed, search, (clock, &search_solve));
        repaired.set(repaired.get() + moved);
        moved
    };
    let repair: Option<Repair> = repair.then_some(&mut repair_pass_of_net);
    let (iterations, costs, position_vars, end) = refine(
        net,
        cfg,
        Pass { max_iterations, relocation, repair, cold: !follows_prior, budget, clock },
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
        main.repaired_groups = repaired.get();
    }
    sol.report.components = reports;
    sol
}
