use super::prelude::*;
use super::relocate::relocate;
use super::system::{Analysis, NodeSystem};
use super::terms::{z_order_keys, Block, Term, NO_VAR};

/// Each node's 1σ position uncertainty `√tr Σᵢᵢ` from the factor the refinement left in
/// `analysis` (`position_vars`: each node's first position variable, `usize::MAX` for none), in
/// networks up to `uncertainty_max_nodes`.
pub(super) fn position_std(
    cfg: &SolverConfig,
    analysis: &Analysis,
    position_vars: &[usize],
) -> Option<Vec<Option<f64>>> {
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

/// A basin repair pass ([`super::repair`]'s, bound to its network by the caller): moves the
/// groups of nodes it finds in a wrong basin, given the nodes' failure levels and whether this
/// is a search pass; returns how many groups moved.
pub(super) type Repair<'c> = &'c mut dyn FnMut(&mut Estimate, &mut [u8], bool) -> usize;

/// What one refinement may do (see [`refine`]).
pub(super) struct Pass<'c> {
    pub(super) max_iterations: usize,
    /// move nodes stuck in a wrong basin to their best local candidate, once settled
    pub(super) relocation: bool,
    /// re-solve groups far costlier than the rest (`[large] repair_basins`)
    pub(super) repair: Option<Repair<'c>>,
    /// a cold start's map, which settles slowly (the step rules of `[large]`)
    pub(super) cold: bool,
    /// see `[large] time_budget_s`
    pub(super) budget: Option<Deadline>,
    /// what the budget and the debug log's timings read
    pub(super) clock: &'c dyn Clock,
}

/// Step 3 (module docs). Returns iterations, (initial, final) cost, each node's first
/// position variable in the last factorised system (`usize::MAX` for a node without), and how
/// it ended.
pub(super) fn refine(
    net: &Network,
    cfg: &SolverConfig,
    Pass { max_iterations, relocation, mut repair, cold, budget, clock }: Pass,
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
    let ranges: Vec<&crate::model::network::Edge> =
        net.edges.iter().filter(|e| est.x[e.a].is_some() && est.x[e.b].is_some()).collect();
    let angles: Vec<&Obs> =
        bearings.iter().filter(|b| est.x[b.i].is_some() && est.x[b.j].is_some() && est.yaw[b.i].is_some()).collect();
    // soft anchors: free, held to their surveyed position by its σ (in node order: the map
    // iterates in no fixed order)
    let mut priors: Vec<(usize, Vec3, f64)> = net
        .anchors
        .iter()
        .filter(|(&i, a)| a.std_m > 0.0 && xv[i] != usize::MAX)
        .map(|(&i, a)| (i, a.position, a.std_m))
        .collect();
    priors.sort_by_key(|p| p.0);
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
            .chain(priors.iter().enumerate().map(|(k, &(i, target, std))| {
                let r = node_rank[i];
                let term = Term::Prior { i: r as u32, xi: var(xv[i]), target, std };
                (key(r, r, ranges.len() + angles.len() + k), term)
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
        } else if b.angle {
            let s = norm(b);
            (cfg.angle_robust.cost(s, b.delta), cfg.angle_robust.weight(s, b.delta))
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
    let t_sys = clock.now_s();
    let mut system = match NodeSystem::new(&order, dim, &xv, &yv, &bs, analysis.pattern.take(), clock) {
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
        ms = clock.ms_since(t_sys) as u64,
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
    let mut last_iteration = 0.0;
    while it < max_iterations {
        // once the large errors are gone (or halfway): nodes stuck in a wrong basin (a mirror
        // position, a bad multilateration) move to their best local candidate, then on
        let settled_for_relocation = settle.is_none_or(|(_, relocation_step)| last_median_step < relocation_step);
        let mut relocate_now =
            !relocated && ((last_gain < 0.05 && settled_for_relocation) || it + 1 > max_iterations / 2);
        if let Some(Deadline { at_s: deadline, budget_s }) = budget {
            let now = clock.now_s();
            if now + last_iteration > deadline {
                end = RefinementEnd::TimeBudget { iterations: it, budget_s };
                break;
            }
            // the relocation and its repair cost about one more iteration (0.6 s at 10⁵ nodes),
            // and the nodes they move need a few iterations to settle (100k / 15 under a 10 s
            // wall: one iteration after them 0.80 m median, one without them 0.68 m): they run
            // only where the budget leaves time for three iterations after them
            if relocate_now && now + 4.0 * last_iteration > deadline {
                relocate_now = false;
            }
        }
        let t_loop = clock.now_s();
        it += 1;
        if relocate_now {
            relocated = true;
            let relocated_nodes = if relocation { relocate(cfg, &ranges, &angles, leveling, est) } else { 0 };
            let moved_groups = repair.as_mut().map_or(0, |r| r(est, &mut failed, false));
            if relocated_nodes + moved_groups > 0 {
                blocks_into(&mut bs, &est.x, &est.yaw);
                current = cost(&bs);
                lambda = 1e-4;
            }
        }
        let t_it = clock.now_s();
        let (g, diag) = system.assemble(&bs, |b| robust(b).1);
        let mut timing = IterationTimes { assemble_ms: clock.ms_since(t_it), ..Default::default() };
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
            let t = clock.now_s();
            let factored = system.pattern.factor(&damped);
            timing.factor_ms += clock.ms_since(t);
            if factored.is_err() {
                lambda *= 10.0;
                continue;
            }
            let t = clock.now_s();
            let step = system.pattern.solve(&neg_g);
            timing.solve_ms += clock.ms_since(t);
            let t = clock.now_s();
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
                        *y = crate::model::geometry::wrap_angle(*y + step[yv[i]]);
                    }
                }
            }
            blocks_into(&mut trial, &x, &yaw);
            let c = cost(&trial);
            timing.evaluate_ms += clock.ms_since(t);
            timing.tries += 1;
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
                    ms = clock.ms_since(t_it),
                    assemble_ms = timing.assemble_ms,
                    factor_ms = timing.factor_ms,
                    solve_ms = timing.solve_ms,
                    evaluate_ms = timing.evaluate_ms,
                    tries = timing.tries,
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
        last_iteration = clock.now_s() - t_loop;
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
            let pass_left = repair.is_some() && end_repairs < end_passes;
            if pass_left && !searching {
                searching = true;
                obs.enter(Stage::Search);
            }
            if pass_left && repair.as_mut().map_or(0, |r| r(est, &mut failed, cfg.large.repair_search)) > 0 {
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

/// Where one refinement iteration's time went (debug log: `RUST_LOG=swarmloc::solve::levelled=debug`).
#[derive(Default)]
pub(super) struct IterationTimes {
    pub(super) assemble_ms: f64,
    /// summed over the damping retries, as are the others below
    pub(super) factor_ms: f64,
    pub(super) solve_ms: f64,
    /// the trial's residual blocks and cost
    pub(super) evaluate_ms: f64,
    pub(super) tries: usize,
}

/// How far an accepted step moved the nodes (the stopping rule's median, and the debug log):
/// slow convergence of a coherent, map-wide motion (many nodes moving about as far) looks
/// different from a few nodes settling.
pub(super) struct StepSizes {
    pub(super) p50: f64,
    pub(super) p90: f64,
    pub(super) max: f64,
    pub(super) over_1m: usize,
}

impl StepSizes {
    pub(super) fn of(step: &[f64], xv: &[usize]) -> Self {
        let moved = crate::solve::report::node_motions(step, xv);
        let at = |q: f64| moved.get(((moved.len().saturating_sub(1)) as f64 * q) as usize).copied().unwrap_or(0.0);
        Self { p50: at(0.5), p90: at(0.9), max: at(1.0), over_1m: moved.iter().filter(|&&m| m > 1.0).count() }
    }
}
