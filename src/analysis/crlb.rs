//! Cramér–Rao lower bound on position error for a measurement log, evaluated at the truth.
//!
//! Parameters: every non-anchor node's position, plus roll, pitch, yaw of every node that has
//! at least one usable bearing of its own (IMU roll/pitch enter as Gaussian priors with
//! `imu_std_rad`). Measurements: each fused range `N(‖xⱼ − xᵢ‖, σᵣ²)`, each bearing a unit
//! vector with isotropic tangent noise σ_θ, so its information is `Jᵀ (I − uuᵀ) J / σ_θ²`.
//! Jacobians by central differences (the bound is evaluated once). Without three anchors the
//! position error is measured after rigid alignment, so the bound projects the covariance onto
//! the complement of the rigid-motion directions (the same gauge `eval` removes); the FIM's
//! pseudo-inverse is taken by dense eigen-decomposition — meant for logs up to a few hundred
//! nodes.

use crate::model::geometry::{rotation_from_ypr, Mat3, Vec3};
use crate::model::network::Network;
use nalgebra::{DMatrix, DVector};
use std::collections::HashMap;

#[derive(Clone, Debug, serde::Serialize)]
pub struct CrlbReport {
    pub nodes: usize,
    pub parameters: usize,
    /// √(tr Σ_pos / nodes): a lower bound on the 3D position RMSE.
    pub rmse_bound_m: f64,
    pub median_node_bound_m: f64,
    /// Standard error of `rmse_bound_m` when it is a stochastic trace estimate (sparse bound).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rmse_bound_stderr_m: Option<f64>,
    /// Median per-node bound on the yaw error (degrees) over the nodes with a bearing of
    /// their own, after the same alignment `eval` applies (dense bound only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub median_yaw_bound_deg: Option<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum CrlbError {
    #[error("node '{0}' of the log has no truth record")]
    MissingTruth(String),
    #[error("too many parameters for the dense bound ({0}; limit {1})")]
    TooLarge(usize, usize),
    #[error("the Fisher information is singular: some node is not localisable from the measurements")]
    Singular,
}

pub struct TruthPose {
    pub position: Vec3,
    pub ypr: (f64, f64, f64),
}

impl TruthPose {
    /// Truth records by node id, in the bound's terms.
    pub fn by_id(truth: &[crate::model::format::TruthRecord]) -> HashMap<String, TruthPose> {
        truth
            .iter()
            .map(|t| {
                let pose = TruthPose { position: Vec3::new(t.x, t.y, t.z), ypr: (t.yaw_rad, t.pitch_rad, t.roll_rad) };
                (t.id.clone(), pose)
            })
            .collect()
    }
}

pub fn crlb(
    net: &Network,
    truth: &HashMap<String, TruthPose>,
    imu_std_rad: f64,
    max_params: usize,
) -> Result<CrlbReport, CrlbError> {
    let n = net.node_count();
    let mut tp = Vec::with_capacity(n);
    for id in &net.ids {
        tp.push(truth.get(id).ok_or_else(|| CrlbError::MissingTruth(id.clone()))?);
    }
    let (pos_idx, rot_idx, npos, np) = layout(net);
    if np > max_params {
        return Err(CrlbError::TooLarge(np, max_params));
    }
    let mut f = DMatrix::<f64>::zeros(np, np);
    fisher(net, &tp, &pos_idx, &rot_idx, imu_std_rad, &mut |p, q, v| f[(p, q)] += v);
    // pseudo-inverse (gauge directions have zero information)
    let eig = f.symmetric_eigen();
    let max_ev = eig.eigenvalues.iter().copied().fold(0.0, f64::max);
    let mut inv_d = DVector::<f64>::zeros(np);
    for k in 0..np {
        let ev = eig.eigenvalues[k];
        inv_d[k] = if ev > 1e-9 * max_ev { 1.0 / ev } else { 0.0 };
    }
    let cov = &eig.eigenvectors * DMatrix::from_diagonal(&inv_d) * eig.eigenvectors.transpose();
    let mut cov_pos = cov.view((0, 0), (npos, npos)).into_owned();
    let mut yaw_align: Option<DVector<f64>> = None;
    let anchors = net.anchors.len();
    if anchors < 3 {
        // project out rigid motions of the free positions: translations and infinitesimal rotations
        let m = npos / 3;
        let centroid =
            (0..n).filter(|&i| pos_idx[i] != usize::MAX).map(|i| tp[i].position).sum::<Vec3>() / m.max(1) as f64;
        let mut g = DMatrix::<f64>::zeros(npos, 6);
        for i in 0..n {
            if pos_idx[i] == usize::MAX {
                continue;
            }
            let p = tp[i].position - centroid;
            for k in 0..3 {
                g[(pos_idx[i] + k, k)] = 1.0;
            }
            let rx = Vec3::new(0.0, -p.z, p.y);
            let ry = Vec3::new(p.z, 0.0, -p.x);
            let rz = Vec3::new(-p.y, p.x, 0.0);
            for (c, v) in [(3, rx), (4, ry), (5, rz)] {
                for k in 0..3 {
                    g[(pos_idx[i] + k, c)] = v[k];
                }
            }
        }
        let gtg = g.transpose() * &g;
        if let Some(inv) = gtg.clone().try_inverse() {
            let fit = &inv * g.transpose();
            let proj = DMatrix::<f64>::identity(npos, npos) - &g * &fit;
            cov_pos = &proj * cov_pos * proj.transpose();
            // the alignment's rotation about z, fitted on the positions, also turns every yaw
            let spin: DVector<f64> = fit.row(5).transpose();
            yaw_align = Some(spin);
        }
    }
    // yaw perturbations (the third rotation entry: R = Rz(yaw) Ry Rx, so a world-z turn) less
    // the alignment's turn: var(δψᵢ − ωz), ωz = spinᵀ δpos
    let yaw_bounds: Vec<f64> = (0..n)
        .filter(|&i| rot_idx[i] != usize::MAX)
        .map(|i| {
            let y = rot_idx[i] + 2;
            let mut var = cov[(y, y)];
            if let Some(spin) = &yaw_align {
                let cross: f64 = (0..npos).map(|p| cov[(y, p)] * spin[p]).sum();
                let pos = cov.view((0, 0), (npos, npos));
                var += -2.0 * cross + (spin.transpose() * pos * spin)[(0, 0)];
            }
            var.max(0.0).sqrt().to_degrees()
        })
        .collect();
    let scored = scored_slots(net, &pos_idx);
    let m = scored.len();
    let per_node: Vec<f64> = scored
        .iter()
        .map(|&k| {
            (cov_pos[(3 * k, 3 * k)] + cov_pos[(3 * k + 1, 3 * k + 1)] + cov_pos[(3 * k + 2, 3 * k + 2)])
                .max(0.0)
                .sqrt()
        })
        .collect();
    let trace: f64 = per_node.iter().map(|v| v * v).sum();
    Ok(CrlbReport {
        nodes: m,
        parameters: np,
        rmse_bound_m: (trace / m.max(1) as f64).sqrt(),
        median_node_bound_m: crate::analysis::eval::median(&per_node),
        rmse_bound_stderr_m: None,
        median_yaw_bound_deg: (!yaw_bounds.is_empty()).then(|| crate::analysis::eval::median(&yaw_bounds)),
    })
}

/// The dense bound while it has at most `max_dense` parameters, else the sparse one (`probes`
/// and `seed` as [`crlb_sparse`]).
pub fn crlb_auto(
    net: &Network,
    truth: &HashMap<String, TruthPose>,
    imu_std_rad: f64,
    max_dense: usize,
    (probes, seed): (usize, u64),
) -> Result<CrlbReport, CrlbError> {
    match crlb(net, truth, imu_std_rad, max_dense) {
        Err(CrlbError::TooLarge(..)) => crlb_sparse(net, truth, imu_std_rad, probes, seed),
        other => other,
    }
}

/// The bound for large logs: the Fisher information assembled sparsely and factorised once;
/// `tr Σ_pos` estimated from `probes` Rademacher vectors on the position entries (Hutchinson),
/// per-node bounds from the same solves (Bekas et al.'s diagonal estimator). Rotation
/// directions no measurement informs are decoupled from the positions; a tiny ridge keeps them
/// invertible without touching the bound. With fewer than three anchors (hard or soft) the
/// rigid motions are free: the ridge then covers every parameter, and each probe's solve is
/// projected onto the complement of the rigid motions of the positions (`P Σ P`, the gauge
/// `eval` removes, as the dense bound does), which takes out what the ridge put there.
pub fn crlb_sparse(
    net: &Network,
    truth: &HashMap<String, TruthPose>,
    imu_std_rad: f64,
    probes: usize,
    seed: u64,
) -> Result<CrlbReport, CrlbError> {
    use rand::{RngExt, SeedableRng};
    let free_gauge = net.anchors.len() < 3;
    let mut tp = Vec::with_capacity(net.node_count());
    for id in &net.ids {
        tp.push(truth.get(id).ok_or_else(|| CrlbError::MissingTruth(id.clone()))?);
    }
    let (pos_idx, rot_idx, npos, np) = layout(net);
    let mut b = crate::sparse::SymmetricBuilder::new(np);
    let mut diagonal = 0.0;
    fisher(net, &tp, &pos_idx, &rot_idx, imu_std_rad, &mut |p, q, v| {
        if p >= q {
            b.add(p, q, v);
        }
        if p == q && p < npos {
            diagonal += v;
        }
    });
    for k in npos..np {
        b.add(k, k, 1e-9);
    }
    if free_gauge {
        // the rigid motions' ridge: far below any measured direction's information
        let ridge = 1e-10 * diagonal / npos.max(1) as f64;
        for k in 0..np {
            b.add(k, k, ridge);
        }
    }
    let chol = b.factor().map_err(|_| CrlbError::Singular)?;
    let project = free_gauge.then(|| RigidProjection::new(&tp, &pos_idx, npos));
    let mut scoring = vec![false; npos / 3];
    for k in scored_slots(net, &pos_idx) {
        scoring[k] = true;
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let probes = probes.max(2);
    let mut diag = vec![0.0; npos];
    let mut traces = Vec::with_capacity(probes);
    for batch in (0..probes).collect::<Vec<_>>().chunks(16) {
        let zs: Vec<Vec<f64>> = batch
            .iter()
            .map(|_| {
                (0..np)
                    .map(|k| {
                        if k < npos {
                            if rng.random::<bool>() {
                                1.0
                            } else {
                                -1.0
                            }
                        } else {
                            0.0
                        }
                    })
                    .collect()
            })
            .collect();
        let zs: Vec<Vec<f64>> = match &project {
            Some(p) => zs.into_iter().map(|z| p.apply(z)).collect(),
            None => zs,
        };
        let mut ys = chol.solve_many(&zs);
        if let Some(p) = &project {
            ys = ys.into_iter().map(|y| p.apply(y)).collect();
        }
        for (z, y) in zs.iter().zip(&ys) {
            let mut t = 0.0;
            for k in 0..npos {
                diag[k] += z[k] * y[k];
                if scoring[k / 3] {
                    t += z[k] * y[k];
                }
            }
            traces.push(t);
        }
    }
    let scored = scored_slots(net, &pos_idx);
    let m = scored.len();
    let mean = traces.iter().sum::<f64>() / probes as f64;
    let var = traces.iter().map(|t| (t - mean).powi(2)).sum::<f64>() / (probes - 1) as f64;
    let stderr_trace = (var / probes as f64).sqrt();
    let rmse = (mean.max(0.0) / m.max(1) as f64).sqrt();
    let per_node: Vec<f64> = scored
        .iter()
        .map(|&k| ((diag[3 * k] + diag[3 * k + 1] + diag[3 * k + 2]) / probes as f64).max(0.0).sqrt())
        .collect();
    Ok(CrlbReport {
        nodes: m,
        parameters: np,
        rmse_bound_m: rmse,
        median_node_bound_m: crate::analysis::eval::median(&per_node),
        // d√T = dT / (2√T), with T = mean / m
        rmse_bound_stderr_m: Some(stderr_trace / m.max(1) as f64 / (2.0 * rmse.max(1e-12))),
        median_yaw_bound_deg: None,
    })
}

/// The position slots (node blocks of three entries) the bound reports: every free node but
/// the soft anchors, whose positions are given (as `eval` leaves anchors out of its figures).
fn scored_slots(net: &Network, pos_idx: &[usize]) -> Vec<usize> {
    (0..net.node_count())
        .filter(|&i| pos_idx[i] != usize::MAX && !net.anchors.contains_key(&i))
        .map(|i| pos_idx[i] / 3)
        .collect()
}

/// The projection of the position entries onto the complement of the rigid motions of the
/// truth's positions (translations and infinitesimal rotations about the centroid): `P = I −
/// G (GᵀG)⁻¹ Gᵀ`, applied in O(n) per vector; rotation entries pass unchanged.
struct RigidProjection {
    g: DMatrix<f64>,
    fit: DMatrix<f64>,
    npos: usize,
}

impl RigidProjection {
    fn new(tp: &[&TruthPose], pos_idx: &[usize], npos: usize) -> Self {
        let free: Vec<usize> = (0..tp.len()).filter(|&i| pos_idx[i] != usize::MAX).collect();
        let centroid = free.iter().map(|&i| tp[i].position).sum::<Vec3>() / free.len().max(1) as f64;
        let mut g = DMatrix::<f64>::zeros(npos, 6);
        for &i in &free {
            let p = tp[i].position - centroid;
            let cols = [
                Vec3::x(),
                Vec3::y(),
                Vec3::z(),
                Vec3::new(0.0, -p.z, p.y),
                Vec3::new(p.z, 0.0, -p.x),
                Vec3::new(-p.y, p.x, 0.0),
            ];
            for (c, v) in cols.iter().enumerate() {
                for k in 0..3 {
                    g[(pos_idx[i] + k, c)] = v[k];
                }
            }
        }
        let gtg = g.transpose() * &g;
        let fit = gtg.try_inverse().unwrap_or_else(|| DMatrix::zeros(6, 6)) * g.transpose();
        Self { g, fit, npos }
    }

    fn apply(&self, mut v: Vec<f64>) -> Vec<f64> {
        let pos = DVector::from_column_slice(&v[..self.npos]);
        let along = &self.g * (&self.fit * &pos);
        for k in 0..self.npos {
            v[k] -= along[k];
        }
        v
    }
}

/// Parameter layout: 3 position entries per non-hard-anchor node, then 3 rotation entries
/// (roll, pitch, yaw perturbations) per node with a bearing of its own.
fn layout(net: &Network) -> (Vec<usize>, Vec<usize>, usize, usize) {
    let n = net.node_count();
    let hard = |i: usize| net.anchors.get(&i).is_some_and(|a| a.std_m == 0.0);
    let mut has_bearing = vec![false; n];
    for e in &net.edges {
        has_bearing[e.a] |= e.bearing_ab.is_some();
        has_bearing[e.b] |= e.bearing_ba.is_some();
    }
    let mut pos_idx = vec![usize::MAX; n];
    let mut rot_idx = vec![usize::MAX; n];
    let mut np = 0;
    for i in 0..n {
        if !hard(i) {
            pos_idx[i] = np;
            np += 3;
        }
    }
    let npos = np;
    for i in 0..n {
        if has_bearing[i] {
            rot_idx[i] = np;
            np += 3;
        }
    }
    (pos_idx, rot_idx, npos, np)
}

/// Adds every measurement's Fisher information at the truth through `add(p, q, v)` (both
/// triangles; the diagonal once).
fn fisher(
    net: &Network,
    tp: &[&TruthPose],
    pos_idx: &[usize],
    rot_idx: &[usize],
    imu_std_rad: f64,
    add: &mut dyn FnMut(usize, usize, f64),
) {
    let n = net.node_count();
    let rot = |i: usize, d: &[f64; 3]| {
        let (y, p, r) = tp[i].ypr;
        rotation_from_ypr(y + d[2], p + d[1], r + d[0])
    };
    for e in &net.edges {
        let (a, b) = (e.a, e.b);
        let u = (tp[b].position - tp[a].position).normalize();
        // range: ∂d/∂x_b = uᵀ
        let mut rows: Vec<(usize, f64)> = Vec::new();
        for (node, s) in [(b, 1.0), (a, -1.0)] {
            if pos_idx[node] != usize::MAX {
                for k in 0..3 {
                    rows.push((pos_idx[node] + k, s * u[k]));
                }
            }
        }
        let w = 1.0 / e.range_std_m.powi(2);
        for &(p, vp) in &rows {
            for &(q, vq) in &rows {
                add(p, q, w * vp * vq);
            }
        }
        for (i, j, bearing) in [(a, b, e.bearing_ab), (b, a, e.bearing_ba)] {
            let Some(bearing) = bearing else { continue };
            // measurement h = R_iᵀ (x_j − x_i)/‖·‖ in body frame; numerical Jacobian (3 × k)
            let h = |xi: Vec3, xj: Vec3, ri: Mat3| ri.transpose() * (xj - xi).normalize();
            let base_r = rot(i, &[0.0; 3]);
            let hb = h(tp[i].position, tp[j].position, base_r);
            let proj = Mat3::identity() - hb * hb.transpose();
            let mut cols: Vec<(usize, Vec3)> = Vec::new();
            let eps = 1e-6;
            for k in 0..3 {
                let mut dk = Vec3::zeros();
                dk[k] = eps;
                if pos_idx[j] != usize::MAX {
                    let d = (h(tp[i].position, tp[j].position + dk, base_r)
                        - h(tp[i].position, tp[j].position - dk, base_r))
                        / (2.0 * eps);
                    cols.push((pos_idx[j] + k, d));
                }
                if pos_idx[i] != usize::MAX {
                    let d = (h(tp[i].position + dk, tp[j].position, base_r)
                        - h(tp[i].position - dk, tp[j].position, base_r))
                        / (2.0 * eps);
                    cols.push((pos_idx[i] + k, d));
                }
                let mut da = [0.0; 3];
                da[k] = eps;
                let mut dm = [0.0; 3];
                dm[k] = -eps;
                let d = (h(tp[i].position, tp[j].position, rot(i, &da))
                    - h(tp[i].position, tp[j].position, rot(i, &dm)))
                    / (2.0 * eps);
                cols.push((rot_idx[i] + k, d));
            }
            let w = 1.0 / bearing.std_rad.powi(2);
            for (p, jp) in &cols {
                for (q, jq) in &cols {
                    add(*p, *q, w * (jp.transpose() * proj * jq)[(0, 0)]);
                }
            }
        }
    }
    // a soft anchor's surveyed position: a Gaussian prior of its σ on each axis
    for (&i, a) in &net.anchors {
        if a.std_m > 0.0 && pos_idx[i] != usize::MAX {
            let w = 1.0 / a.std_m.powi(2);
            for k in 0..3 {
                add(pos_idx[i] + k, pos_idx[i] + k, w);
            }
        }
    }
    for i in 0..n {
        if rot_idx[i] != usize::MAX && net.attitude.contains_key(&i) {
            let w = 1.0 / imu_std_rad.powi(2);
            add(rot_idx[i], rot_idx[i], w); // roll
            add(rot_idx[i] + 1, rot_idx[i] + 1, w); // pitch
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{simulate, SimConfig};

    /// Three nodes with near-exact ranges and attitudes (information ~10⁶, inside the
    /// pseudo-inverse's 10⁻⁹ range), each bearing on the other two with
    /// σ: after the alignment only the bearings inform a yaw, two of them, so its bound is
    /// σ/√2.
    #[test]
    fn yaw_bound_of_a_triangle_is_sigma_over_root_two() {
        use crate::model::format::{AttitudeRecord, RangeRecord, Record, TruthRecord};
        let sigma = 3f64.to_radians();
        let pos = [Vec3::new(0.0, 0.0, 0.0), Vec3::new(10.0, 0.0, 0.0), Vec3::new(5.0, 75f64.sqrt(), 0.0)];
        // each node looks along the bisector of its two peers: they are at ±30° azimuth
        let yaw = [30f64.to_radians(), 150f64.to_radians(), (-90f64).to_radians()];
        let id = |i: usize| format!("n{i}");
        let mut records = Vec::new();
        for i in 0..3 {
            records.push(Record::Attitude(AttitudeRecord {
                t: 0.0,
                node: id(i),
                roll_rad: 0.0,
                pitch_rad: 0.0,
                yaw_rad: None,
            }));
            for j in (0..3).filter(|&j| j != i) {
                let d = pos[j] - pos[i];
                records.push(Record::Range(RangeRecord {
                    t: 0.0,
                    from: id(i),
                    to: id(j),
                    range_m: d.norm(),
                    range_std_m: Some(1e-3),
                    azimuth_rad: Some(crate::model::geometry::wrap_angle(d.y.atan2(d.x) - yaw[i])),
                    elevation_rad: Some(0.0),
                    angle_std_rad: Some(sigma),
                    los: Some(true),
                }));
            }
        }
        let net = Network::from_records(&records, &crate::model::network::MeasurementDefaults::default());
        let truth: Vec<TruthRecord> = (0..3)
            .map(|i| TruthRecord {
                id: id(i),
                x: pos[i].x,
                y: pos[i].y,
                z: pos[i].z,
                roll_rad: 0.0,
                pitch_rad: 0.0,
                yaw_rad: yaw[i],
                anchor: false,
            })
            .collect();
        let r = crlb(&net, &TruthPose::by_id(&truth), 1e-3, 100).unwrap();
        let want = sigma.to_degrees() / 2f64.sqrt();
        let got = r.median_yaw_bound_deg.unwrap();
        assert!((got - want).abs() < 0.01 * want, "yaw bound {got}° against σ/√2 = {want}°");
        assert!(r.median_node_bound_m < 1e-2, "positions are exact: {}", r.median_node_bound_m);
    }

    /// The sparse stochastic bound agrees with the dense exact one where both apply.
    #[test]
    fn sparse_bound_matches_dense() {
        let cfg = SimConfig { anchors: 4, nodes: 40, ..SimConfig::preset("field50").unwrap() }.los_only();
        let sc = simulate(&cfg).unwrap();
        let net = Network::from_records(&sc.records, &crate::model::network::MeasurementDefaults::default());
        let truth = TruthPose::by_id(&sc.truth_poses());
        let imu = 1f64.to_radians();
        let dense = crlb(&net, &truth, imu, 10_000).unwrap();
        let sparse = crlb_sparse(&net, &truth, imu, 2000, 7).unwrap();
        let rel = (sparse.rmse_bound_m - dense.rmse_bound_m).abs() / dense.rmse_bound_m;
        assert!(rel < 0.03, "dense {} vs sparse {}", dense.rmse_bound_m, sparse.rmse_bound_m);
        let se = sparse.rmse_bound_stderr_m.unwrap();
        assert!(se > 0.0 && se < 0.02 * dense.rmse_bound_m, "stderr {se}");
        assert_eq!(dense.nodes, sparse.nodes);
    }

    /// Without anchors the sparse bound projects out the rigid motions, as the dense one does:
    /// the two agree, and a soft anchor's prior is information in both.
    #[test]
    fn sparse_bound_matches_dense_without_anchors_and_with_soft_ones() {
        let cfg = SimConfig { anchors: 4, nodes: 40, ..SimConfig::preset("field50").unwrap() }.los_only();
        let sc = simulate(&cfg).unwrap();
        let mut net = Network::from_records(&sc.records, &crate::model::network::MeasurementDefaults::default());
        let truth = TruthPose::by_id(&sc.truth_poses());
        let imu = 1f64.to_radians();
        let hard = crlb(&net, &truth, imu, 10_000).unwrap();
        let anchors = std::mem::take(&mut net.anchors);
        let dense = crlb(&net, &truth, imu, 10_000).unwrap();
        let sparse = crlb_sparse(&net, &truth, imu, 4000, 7).unwrap();
        let rel = (sparse.rmse_bound_m - dense.rmse_bound_m).abs() / dense.rmse_bound_m;
        assert!(rel < 0.05, "dense {} vs sparse {}", dense.rmse_bound_m, sparse.rmse_bound_m);
        let rel = (sparse.median_node_bound_m - dense.median_node_bound_m).abs() / dense.median_node_bound_m;
        assert!(
            rel < 0.1,
            "median per node: dense {} vs sparse {}",
            dense.median_node_bound_m,
            sparse.median_node_bound_m
        );
        // the same anchors surveyed to 1 cm: between the free network's bound and the hard one's
        net.anchors =
            anchors.into_iter().map(|(i, a)| (i, crate::model::network::Anchor { std_m: 0.01, ..a })).collect();
        let soft = crlb(&net, &truth, imu, 10_000).unwrap();
        let soft_sparse = crlb_sparse(&net, &truth, imu, 4000, 7).unwrap();
        assert!(soft.rmse_bound_m >= hard.rmse_bound_m * 0.999, "{} vs hard {}", soft.rmse_bound_m, hard.rmse_bound_m);
        assert!(soft.rmse_bound_m < 1.1 * hard.rmse_bound_m, "{} vs hard {}", soft.rmse_bound_m, hard.rmse_bound_m);
        let rel = (soft_sparse.rmse_bound_m - soft.rmse_bound_m).abs() / soft.rmse_bound_m;
        assert!(rel < 0.05, "soft: dense {} vs sparse {}", soft.rmse_bound_m, soft_sparse.rmse_bound_m);
    }
}
