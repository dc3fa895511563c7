use super::prelude::*;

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
/// (docs/results/city-scale.md, "Heights from the elevations").
pub(super) fn level_heights(
    net: &Network,
    cfg: &SolverConfig,
    (bearings, leveling): (&[Obs], &[Mat3]),
    est: &mut Estimate,
    clock: &dyn Clock,
) {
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
        let t = clock.now_s();
        let mut values = vec![0.0; entries.len()];
        let mut rhs = vec![0.0; dim];
        for (&(a, b, dz, sigma, bearing), &ab) in terms.iter().zip(&slots) {
            // the first pass unweighted: the start's heights are no measure of a bearing
            let res = (z[b] - z[a] - dz) / sigma;
            let w = if bearing && pass > 0 { cfg.angle_robust.weight(res.abs(), cfg.angle_robust_delta) } else { 1.0 }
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
        tracing::debug!(ms = clock.ms_since(t), "heights pass");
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
