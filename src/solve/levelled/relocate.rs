use super::frame::yaw_of;
use super::prelude::*;

/// Moves every node whose residuals are far beyond their noise to the best of its local
/// candidates (multilateration from its peers, a placed peer's bearing of it, its mirror image
/// through its peers' plane), judged by the node's own robust cost with its yaw re-fitted.
/// Returns how many moved.
pub(super) fn relocate(
    cfg: &SolverConfig,
    ranges: &[&crate::model::network::Edge],
    angles: &[&Obs],
    leveling: &[Mat3],
    est: &mut Estimate,
) -> usize {
    let n = est.x.len();
    let mut range_of: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (k, e) in ranges.iter().enumerate() {
        range_of[e.a].push(k);
        range_of[e.b].push(k);
    }
    let mut own: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut seen: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (k, b) in angles.iter().enumerate() {
        own[b.i].push(k);
        seen[b.j].push(k);
    }
    // node i's cost at position p (yaw re-fitted from its own bearings); (cost, terms, yaw)
    let local = |x: &[Option<Vec3>], yaw: &[Option<f64>], i: usize, p: Vec3| -> (f64, usize, Option<f64>) {
        let mut c = 0.0;
        let mut terms = 0;
        for &k in &range_of[i] {
            let e = ranges[k];
            let Some(q) = x[e.other(i)] else { continue };
            c += cfg.robust.range(((p - q).norm() - e.range_m) / e.range_std_m, cfg.robust_delta, cfg.one_sided(e)).0;
            terms += 1;
        }
        for &k in &seen[i] {
            let b = angles[k];
            let (Some(q), Some(y)) = (x[b.i], yaw[b.i]) else { continue };
            let m = b.range * (rot_z(y) * leveling[b.i] * b.u_body);
            c += cfg.robust.cost(((p - q) - m).norm() / (b.range * b.std_rad).max(1e-3), b.delta);
            terms += 1;
        }
        let pairs: Vec<BearingPair> = own[i]
            .iter()
            .filter_map(|&k| {
                let b = angles[k];
                let d = x[b.j]? - p;
                let dn = d.norm();
                (dn > 1e-6).then(|| BearingPair { u_body: b.u_body, d_world: d / dn, weight: 1.0 })
            })
            .collect();
        let new_yaw = wahba(&pairs, Some(&leveling[i])).map(|r| yaw_of(&r, &leveling[i]));
        if let Some(y) = new_yaw.or(yaw[i]) {
            for &k in &own[i] {
                let b = angles[k];
                let Some(q) = x[b.j] else { continue };
                let m = b.range * (rot_z(y) * leveling[b.i] * b.u_body);
                c += cfg.robust.cost(((q - p) - m).norm() / (b.range * b.std_rad).max(1e-3), b.delta);
                terms += 1;
            }
        }
        (c, terms, new_yaw)
    };
    let snapshot_x = est.x.clone();
    let snapshot_yaw = est.yaw.clone();
    let moves: Vec<(usize, Vec3, Option<f64>)> = (0..n)
        .into_par_iter()
        .filter_map(|i| {
            let p0 = snapshot_x[i]?;
            if est.hold_x[i] {
                return None;
            }
            let (c0, terms, _) = local(&snapshot_x, &snapshot_yaw, i, p0);
            // mean cost per term beyond 3σ-equivalent (Huber cost of 3 is 4.0 at δ = 2)
            if terms == 0 || c0 / (terms as f64) < 4.0 {
                return None;
            }
            let peers: Vec<(Vec3, f64, f64)> = range_of[i]
                .iter()
                .filter_map(|&k| {
                    let e = ranges[k];
                    snapshot_x[e.other(i)].map(|q| (q, e.range_m, e.range_std_m))
                })
                .collect();
            let mut cands: Vec<Vec3> = Vec::new();
            if peers.len() >= 3 {
                cands.push(crate::solve::multilateration::multilaterate(&peers).0);
                // mirror image through the peers' best-fit plane
                let c = peers.iter().map(|p| p.0).sum::<Vec3>() / peers.len() as f64;
                let mut cov = Mat3::zeros();
                for p in &peers {
                    cov += (p.0 - c) * (p.0 - c).transpose();
                }
                let eig = cov.symmetric_eigen();
                let k = (0..3).min_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b])).unwrap_or(2);
                let nrm = eig.eigenvectors.column(k).into_owned();
                cands.push(p0 - 2.0 * (p0 - c).dot(&nrm) * nrm);
            }
            for &k in &seen[i] {
                let b = angles[k];
                if let (Some(q), Some(y)) = (snapshot_x[b.i], snapshot_yaw[b.i]) {
                    cands.push(q + b.range * (rot_z(y) * leveling[b.i] * b.u_body));
                }
            }
            let mut best: Option<(f64, Vec3, Option<f64>)> = None;
            for p in cands {
                let (c, _, y) = local(&snapshot_x, &snapshot_yaw, i, p);
                if c < 0.5 * c0 && best.as_ref().is_none_or(|b| c < b.0) {
                    best = Some((c, p, y));
                }
            }
            best.map(|(_, p, y)| (i, p, y))
        })
        .collect();
    for &(i, p, y) in &moves {
        est.x[i] = Some(p);
        if y.is_some() && !est.hold_yaw[i] {
            est.yaw[i] = y;
        }
    }
    moves.len()
}
