use super::prelude::*;

/// The fixed context of one incremental initialisation: the graph and its bearing equations.
#[derive(Clone, Copy)]
pub(super) struct Growth<'a> {
    pub(super) net: &'a Network,
    pub(super) adj: &'a [Vec<usize>],
    pub(super) eqs: &'a [LinEq],
    pub(super) eqs_of: &'a [Vec<usize>],
    pub(super) unit_of: &'a [usize],
}

/// What the incremental initialisation has placed so far.
#[derive(Clone, Copy)]
pub(super) struct Placed<'a> {
    pub(super) x: &'a [Vec3],
    pub(super) placed: &'a [bool],
    /// Yaw of each unit's frame.
    pub(super) theta: &'a [f64],
    /// Whether each unit's yaw is known (its bearings usable).
    pub(super) yaw_known: &'a [bool],
}

/// One bearing equation `xⱼ − xᵢ = r · Rz(θ_unit(i)) · v` (v in the measuring unit's frame).
pub(super) struct LinEq {
    pub(super) i: usize,
    pub(super) j: usize,
    pub(super) v: Vec3,
    pub(super) r: f64,
    pub(super) std: f64,
}

/// Solves one unit's node positions (and its yaw, when `with_rot`) against the placed nodes.
/// Returns positions in `nodes` order, the unit yaw, and whether the result passed the checks.
pub(super) fn solve_unit(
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
        let scale = (1.4826 * crate::analysis::eval::median(&resid)).max(1.0);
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
pub(super) fn ranges_to_placed(g: &Growth, nodes: &[usize], unit: usize, p: &Placed) -> Vec<(usize, Vec3, f64, f64)> {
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
pub(super) fn register_unit_by_ranges(
    g: &Growth,
    nodes: &[usize],
    unit: usize,
    p: &Placed,
) -> Option<(Vec<Vec3>, f64)> {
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
