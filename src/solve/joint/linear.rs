use super::growth::{register_unit_by_ranges, solve_unit, Growth, LinEq, Placed};
use super::prelude::*;
use super::ranges::register_by_ranges;

impl LocalProblem {
    /// Incremental linear initialisation on displacement vectors (see module docs).
    ///
    /// Units are the usable orientation clusters (unknown yaw as a (cos, sin) 2-vector) and the
    /// remaining nodes (no rotation unknown; their own bearings wait for the refinement). The
    /// seed unit fixes the frame; a unit joins once it has enough link equations to the placed
    /// set to be rigid with it (two, or one for a rotation-free node), solved by a small sparse
    /// least squares with Cauchy reweighting. A unit whose solved 2-vector is far from unit
    /// length (a sign of a wrong angle or a non-rigid joint) waits for more links.
    pub(super) fn init_linear(
        &self,
        cl: &crate::solve::orientation::YawClusters,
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
                crate::model::geometry::kabsch(&from, &to, None, true)
            } else {
                crate::model::geometry::RigidMotion { rotation: Mat3::identity(), translation: to[0] - from[0] }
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
}
