//! Localization of a network: the Locate3D joint range–angle objective, solved on one of three
//! paths chosen by the network's size, and the range-only baseline.
//!
//! **Objective.** With positions `X` and per-node rotations `Rᵢ` (body → world),
//! `L(X) = Σ wʳ (r̂ − ‖xⱼ − xᵢ‖)² / Σ r̂ + Σ wᶿ (1 − cos θ)`, θ the angle between the measured
//! direction `Rᵢuᵢⱼ` and the predicted `ûᵢⱼ = (xⱼ − xᵢ)/‖xⱼ − xᵢ‖`. Since `1 − cos θ = ½‖û − Ru‖²`
//! for unit vectors, the angle term is a least-squares residual on direction vectors. swarmloc
//! picks the weights that make `L` the Gaussian negative log-likelihood: `wʳ = Σ r̂ / σᵣ²`,
//! `wᶿ = 2 / σ_θ²` (σ from each record, else the configured defaults), so the normalisation by
//! `Σ r̂` is kept exactly and cancels; `angle_weight` rescales wᶿ for ablations.
//!
//! **Paths** (this module chooses; each is a module of its own):
//! - [`joint`]: every rigid subgraph on its own, each node's full rotation solved with the
//!   positions, a search over several starts per subgraph. Networks under `[large] min_nodes`
//!   (250), and every range-only solve.
//! - [`levelled`]: positions and yaws on frames levelled by the IMU's roll and pitch, one start
//!   without restarts and one sparse factorisation per iteration, so its cost grows with the
//!   edges. From `[large] min_nodes`.
//! - [`tiles`]: the largest component cut into tiles solved on the levelled path in parallel and
//!   stitched. From `[large] tiled_min_nodes` (50,000).
//!
//! Shared stages: [`orientation`] (relative yaws from reciprocal angles), [`mds`] (SMACOF, the
//! range-only start), [`multilateration`]. Time enters through a [`clock::Clock`] the caller
//! passes in ([`Options::clock`]): the solver never reads the system clock, so a solve under a
//! time budget can be replayed with a scripted one.

pub mod bearings;
pub mod clock;
pub mod config;
pub mod health;
pub mod joint;
pub mod levelled;
pub mod mds;
pub mod mirror;
pub mod multilateration;
pub mod nlos;
pub mod orientation;
pub mod report;
pub mod tiles;

pub use config::{in_world_frame, LargeConfig, SolverConfig};
pub use levelled::Analysis;
pub use report::{
    ComponentReport, NodePose, PriorPose, Quiet, RefinementEnd, Solution, SolveReport, Stage, StageObserver,
    UnplacedReason,
};

use crate::model::format::PoseRecord;
use crate::model::geometry::ypr_from_rotation;
use crate::model::network::Network;
use clock::{Clock, WallClock};

/// How a solve starts.
#[derive(Clone, Copy, Debug, Default)]
pub enum Start<'a> {
    /// Every cold start of its path.
    #[default]
    Cold,
    /// From a previous map (indexed like `net.ids`) in each component it covers at least half
    /// of: the rest are placed by ranges and the whole component refined, in the prior's frame
    /// (its first node, or the anchors, hold the gauge). Components it does not cover are
    /// solved cold. Never by tiles.
    Warm(&'a [Option<PriorPose>]),
    /// Every cold start, with the prior as one more candidate where it covers at least half of
    /// a component: the lowest cost wins.
    Candidate(&'a [Option<PriorPose>]),
}

/// What a solve is given besides the network and its settings.
pub struct Options<'a> {
    pub start: Start<'a>,
    /// Where time comes from: `[large] time_budget_s` and the debug log's timings.
    pub clock: &'a dyn Clock,
    /// For one of a sequence of solves of a network that changes little (a leader's rounds):
    /// the last one's symbolic factorisation, reused on the levelled path where the pattern
    /// allows and updated ([`Analysis`]).
    pub analysis: Option<&'a mut Analysis>,
}

static WALL_CLOCK: std::sync::LazyLock<WallClock> = std::sync::LazyLock::new(WallClock::default);

impl<'a> Options<'a> {
    /// `start`, on the system's monotonic clock, with no analysis carried.
    pub fn new(start: Start<'a>) -> Self {
        Self { start, clock: &*WALL_CLOCK, analysis: None }
    }

    pub fn warm(prior: &'a [Option<PriorPose>]) -> Self {
        Self::new(Start::Warm(prior))
    }

    pub fn candidate(prior: &'a [Option<PriorPose>]) -> Self {
        Self::new(Start::Candidate(prior))
    }

    pub fn reusing(self, analysis: &'a mut Analysis) -> Self {
        Self { analysis: Some(analysis), ..self }
    }

    pub fn with_clock(self, clock: &'a dyn Clock) -> Self {
        Self { clock, ..self }
    }
}

/// Solves `net` from every cold start (see [`solve_with`]).
pub fn solve(net: &Network, cfg: &SolverConfig, obs: &mut dyn StageObserver) -> Solution {
    solve_with(net, cfg, Options::new(Start::Cold), obs)
}

/// Solves every rigid subgraph of `net` (every connected component when `rigid_subgraphs` is
/// off) on the path its size calls for (module docs), with the bearings the checks of
/// [`bearings`] believe: the triangle test first, and after a cold solve the residual check,
/// which solves again from the first solution without the bearings it drops.
/// `prior` without the entries a solve cannot start from, or `None` when every entry is usable:
/// a position or rotation that is not finite, or a node at the same point as a peer it measured
/// (a warm start has no direction between two coincident nodes: a map that put a swarm on one
/// point made every cost NaN). Those nodes are placed as if the prior lacked them.
pub fn usable_prior(net: &Network, prior: &[Option<PriorPose>]) -> Option<Vec<Option<PriorPose>>> {
    let finite = |p: &PriorPose| {
        p.position.iter().all(|v| v.is_finite()) && p.rotation.is_none_or(|r| r.iter().all(|v| v.is_finite()))
    };
    let mut bad: Vec<bool> = prior.iter().map(|p| p.as_ref().is_some_and(|p| !finite(p))).collect();
    for e in &net.edges {
        if let (Some(Some(a)), Some(Some(b))) = (prior.get(e.a), prior.get(e.b)) {
            if (a.position - b.position).norm() < 1e-6 {
                bad[e.a] = true;
                bad[e.b] = true;
            }
        }
    }
    bad.iter().any(|&b| b).then(|| prior.iter().zip(&bad).map(|(p, &b)| if b { None } else { *p }).collect())
}

pub fn solve_with(net: &Network, cfg: &SolverConfig, opts: Options, obs: &mut dyn StageObserver) -> Solution {
    let cleaned;
    let opts = match opts.start {
        Start::Warm(p) | Start::Candidate(p) => match usable_prior(net, p) {
            Some(c) => {
                cleaned = c;
                let start = if matches!(opts.start, Start::Warm(_)) {
                    Start::Warm(&cleaned)
                } else {
                    Start::Candidate(&cleaned)
                };
                Options { start, clock: opts.clock, analysis: opts.analysis }
            }
            None => opts,
        },
        Start::Cold => opts,
    };
    let cfg = &*cfg.for_network(net);
    let mut vetted = std::borrow::Cow::Borrowed(net);
    let mut counts = bearings::BearingCounts { outside_fov: net.stats.angles_outside_fov, ..Default::default() };
    let (start, clock) = (opts.start, opts.clock);
    let cold = matches!(start, Start::Cold | Start::Candidate(_));
    // (not where a cold solve may go by tiles: the bearings it drops there cost the tiled
    // 100,000-node city 16 % of its accuracy, 1.08 m against 0.93 m, where the same network
    // solved whole, and its 10,000-node cut, lose nothing to them)
    let may_tile = cold
        && cfg.large.tile_nodes > 0
        && net.node_count() >= cfg.large.tiled_min_nodes.max(2 * cfg.large.tile_nodes)
        && cfg.takes_levelled_path(net);
    if cfg.bearings.triangles && !may_tile {
        let mut checked = net.clone();
        counts.inconsistent = bearings::drop_inconsistent(&mut checked, &cfg.bearings);
        if counts.inconsistent > 0 {
            vetted = std::borrow::Cow::Owned(checked);
        }
    }
    let mut sol = solve_on_path(&vetted, cfg, opts, obs);
    let mut nlos_model = None;
    // the bearings' kernel of the solve whose map is returned
    let mut final_kernel = (cfg.angle_robust, cfg.angle_robust_delta);
    // (not under a time budget: the first solve has spent it; not after a tiled solve, which
    // is tiled because the network is too large to solve whole, warm or cold)
    let second = cold
        && net.node_count() <= cfg.bearings.resolve_max_nodes
        && !cfg.range_only
        && cfg.large.time_budget_s.is_none()
        && sol.report.tiles == 0;
    if second && cfg.bearings.mirror {
        if let Some(mirrored) = mirror::mirrored_prior(&vetted, &sol) {
            let alt = solve_on_path(&vetted, cfg, Options::warm(&mirrored).with_clock(clock), obs);
            let (best, won) = mirror::cheaper_per_subgraph(sol, alt);
            sol = best;
            counts.mirrored_subgraphs = won;
        }
    }
    if second && (cfg.bearings.residual_sigma > 0.0 || cfg.nlos.fit || cfg.angle_robust != cfg.bearings.final_kernel) {
        // what the first solve says of the measurements: bearings far off it, and which
        // ranges are NLOS; solved again from it where either changes the network
        let base = vetted.clone().into_owned();
        let kept = |n: &Network| -> Vec<(bool, bool)> {
            n.edges.iter().map(|e| (e.bearing_ab.is_some(), e.bearing_ba.is_some())).collect()
        };
        let mut again = SolverConfig {
            angle_robust: cfg.bearings.final_kernel,
            angle_robust_delta: cfg.bearings.final_delta,
            ..cfg.clone()
        };
        // the second solve continues the first: as many iterations as it was allowed
        again.large.warm_iterations = cfg.large.iterations;
        let kernel_changes = again.angle_robust != cfg.angle_robust;
        let mut last_kept = None;
        for pass in 0..cfg.bearings.residual_passes.max(1) {
            let prior = sol.as_prior(base.node_count());
            let mut checked = base.clone();
            counts.residual = bearings::drop_by_residual(&mut checked, &prior, &cfg.bearings);
            nlos_model = cfg.nlos.fit.then(|| nlos::fit(&checked, &prior, &cfg.nlos)).flatten();
            if let Some(model) = &nlos_model {
                nlos::apply(&mut checked, model);
            }
            // (a pass without a model solves with the first solve's NLOS prior)
            again.nlos_bias_prior_m = nlos_model.as_ref().map_or(cfg.nlos_bias_prior_m, |m| m.bias_mean_m);
            again.nlos_bias_prior_min_share = if nlos_model.is_some() { 0.0 } else { cfg.nlos_bias_prior_min_share };
            if pass == 0 && counts.residual == 0 && nlos_model.is_none() && !kernel_changes {
                break;
            }
            // a later pass that keeps the bearings the last one kept would solve the same again
            let now_kept = kept(&checked);
            if last_kept.as_ref() == Some(&now_kept) {
                break;
            }
            last_kept = Some(now_kept);
            let first = std::mem::replace(
                &mut sol,
                solve_on_path(&checked, &again, Options::warm(&prior).with_clock(clock), obs),
            );
            sol.inherit(&first);
            final_kernel = (again.angle_robust, again.angle_robust_delta);
            vetted = std::borrow::Cow::Owned(checked);
        }
    }
    counts.used =
        vetted.edges.iter().map(|e| usize::from(e.bearing_ab.is_some()) + usize::from(e.bearing_ba.is_some())).sum();
    sol.report.bearings = counts;
    sol.report.nlos = nlos_model;
    let (kernel, kernel_delta) = final_kernel;
    let downweighted = health::assess(&vetted, &mut sol, kernel_delta);
    if kernel != crate::model::robust::RobustKernel::None {
        sol.report.bearings.downweighted = downweighted;
    }
    sol
}

/// [`solve_with`] on the bearings given: the path the network's size calls for.
fn solve_on_path(net: &Network, cfg: &SolverConfig, opts: Options, obs: &mut dyn StageObserver) -> Solution {
    let Options { start, clock, analysis } = opts;
    if !cfg.takes_levelled_path(net) {
        return match start {
            Start::Cold => joint::solve(net, cfg, None, obs),
            Start::Warm(p) => joint::solve(net, cfg, Some((p, true)), obs),
            Start::Candidate(p) => joint::solve(net, cfg, Some((p, false)), obs),
        };
    }
    match start {
        Start::Cold => cold_levelled(net, cfg, obs, clock),
        Start::Warm(p) => match analysis {
            Some(a) => levelled::solve(net, cfg, Some(p), obs, clock, a),
            None => levelled::solve(net, cfg, Some(p), obs, clock, &mut Analysis::default()),
        },
        Start::Candidate(p) => {
            // the cold start and the prior, each refined: the lower cost wins
            let cost = |s: &Solution| s.report.components.iter().map(|c| c.final_cost).sum::<f64>();
            let cold = cold_levelled(net, cfg, obs, clock);
            let warm = levelled::solve(net, cfg, Some(p), obs, clock, &mut Analysis::default());
            let placed = |s: &Solution| s.poses.len();
            if (placed(&warm), -cost(&warm)) >= (placed(&cold), -cost(&cold)) {
                warm
            } else {
                cold
            }
        }
    }
}

/// A cold solve on the levelled path: by tiles where the largest component is large enough
/// ([`tiles`]), its other components then solved as a network of their own; else whole.
fn cold_levelled(net: &Network, cfg: &SolverConfig, obs: &mut dyn StageObserver, clock: &dyn Clock) -> Solution {
    let Some(tiles::Tiled { mut solution, rest }) = tiles::solve(net, cfg, obs, clock) else {
        return levelled::solve(net, cfg, None, obs, clock, &mut Analysis::default());
    };
    if !rest.is_empty() {
        let other = solve_with(&net.induced(&rest), cfg, Options::new(Start::Cold).with_clock(clock), &mut Quiet);
        let sol = &mut solution;
        let offset = sol.report.components.len();
        sol.poses.extend(other.poses.into_iter().map(|p| NodePose {
            node: rest[p.node],
            subgraph: p.subgraph + offset,
            ..p
        }));
        sol.report.unplaced.extend(other.report.unplaced.into_iter().map(|(i, r)| (rest[i], r)));
        sol.report
            .components
            .extend(other.report.components.into_iter().map(|c| ComponentReport { id: c.id + offset, ..c }));
        sol.report.bearings_used += other.report.bearings_used;
    }
    solution.poses.sort_by_key(|p| p.node);
    solution
}

/// Pose records for a solution, stamped `t`.
pub fn pose_records(net: &Network, sol: &Solution, t: f64) -> Vec<PoseRecord> {
    sol.poses
        .iter()
        .map(|p| {
            let (yaw, pitch, roll) = match (p.rotation, p.roll_pitch) {
                (Some(r), _) => {
                    let (y, pi, ro) = ypr_from_rotation(&r);
                    (Some(y), Some(pi), Some(ro))
                }
                (None, Some((r, pi))) => (None, Some(pi), Some(r)),
                (None, None) => (None, None, None),
            };
            PoseRecord {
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
