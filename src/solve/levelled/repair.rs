use super::costs::{bearing_cost, node_costs, range_cost};
use super::frame::{anchor_gauge, yaw_of};
use super::prelude::*;
use super::refine::{refine, Pass};
use super::start::grow;
use super::system::Analysis;

/// The sub-network of a basin repair's group (`members`, sorted): the group, and, as hard
/// anchors with their yaws as known headings, the placed peers around it. Returns it with each
/// of its nodes' index in `net`.
pub(super) fn group_network(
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
                sub.anchors.entry(lj).or_insert(crate::model::network::Anchor { position: xj, std_m: 0.0 });
                if let Some(y) = snapshot.yaw[j] {
                    sub.heading.insert(lj, y);
                }
            }
            sub.edges.push(crate::model::network::Edge { a: local[&e.a], b: local[&e.b], ..e.clone() });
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

/// How a repair's search solves a group's sub-network from every cold start: the path its size
/// calls for (the caller's: [`super::solve`] binds it).
pub(super) type SearchSolve<'s> = &'s (dyn Fn(&Network, &SolverConfig) -> Solution + Sync);

/// A basin repair's group solved again by the multi-start search on its sub-network
/// ([`group_network`]): the full search, since fewer SMACOF starts (4) or seed clusters (1) lose
/// groups at 10k. Returns the new position and yaw of each member placed.
pub(super) fn search_group(
    sub_cfg: &SolverConfig,
    leveling: &[Mat3],
    snapshot: &Estimate,
    (net, adj, members): (&Network, &[Vec<usize>], &[usize]),
    search_solve: SearchSolve,
) -> std::collections::HashMap<usize, (Vec3, Option<f64>)> {
    let (sub, global) = group_network(net, snapshot, (adj, members));
    let sol = search_solve(&sub, sub_cfg);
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
pub(super) fn solve_group(
    net: &Network,
    sub_cfg: &SolverConfig,
    leveling: &[Mat3],
    snapshot: &Estimate,
    (adj, members): (&[Vec<usize>], &[usize]),
    clock: &dyn Clock,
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
            Pass { max_iterations: 20, relocation: true, repair: None, cold: false, budget: None, clock },
            (&sub_bearings, &sub_leveling),
            &mut e,
            &mut crate::solve::report::Quiet,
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
pub(super) type NodeMove = (usize, Vec3, Option<f64>);

/// A group a basin-repair pass tries: its members (sorted), the nodes whose tabu it sets when it
/// fails (its suspects, or a gross residual's seed), and the level it sets them to (1: tried by
/// the two starts, 2: also by the search, 3: a gross residual's group, searched).
pub(super) struct RepairGroup {
    pub(super) members: Vec<usize>,
    pub(super) keys: Vec<usize>,
    pub(super) level: u8,
}

/// One [`repair_basins`] pass, logged; returns the groups moved.
pub(super) fn repair_pass(
    net: &Network,
    cfg: &SolverConfig,
    bl: (&[Obs], &[Mat3]),
    est: &mut Estimate,
    failed: &mut [u8],
    search: bool,
    (clock, search_solve): (&dyn Clock, SearchSolve),
) -> usize {
    let t = clock.now_s();
    let (groups, moved) = repair_basins(net, cfg, bl, est, failed, search, (clock, search_solve));
    tracing::debug!(ms = clock.ms_since(t), groups, moved, "basin repair");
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
pub(super) fn repair_basins(
    net: &Network,
    cfg: &SolverConfig,
    (bearings, leveling): (&[Obs], &[Mat3]),
    est: &mut Estimate,
    failed: &mut [u8],
    search: bool,
    (clock, search_solve): (&dyn Clock, SearchSolve),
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
            let mut new_x = solve_group(net, &sub_cfg, leveling, snapshot, (&adj, &members[..]), clock);
            let mut after = cost_of(&new_x);
            if after >= 0.99 * before && search {
                let t = clock.now_s();
                let searched = search_group(&sub_cfg, leveling, snapshot, (net, &adj, &members[..]), search_solve);
                let c = cost_of(&searched);
                tracing::debug!(
                    nodes = members.len(),
                    ms = clock.ms_since(t),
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
pub(super) fn gross_groups(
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
