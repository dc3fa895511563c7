use super::prelude::*;

/// Each node's share of the robust cost at `est`: half of every range and bearing term it is an
/// end of (the terms of [`refine`], whitened and through the kernel).
pub(super) fn node_costs(
    net: &Network,
    cfg: &SolverConfig,
    (bearings, leveling): (&[Obs], &[Mat3]),
    est: &Estimate,
) -> Vec<f64> {
    let mut c = vec![0.0; net.node_count()];
    for e in &net.edges {
        if let (Some(xa), Some(xb)) = (est.x[e.a], est.x[e.b]) {
            let h = range_cost(cfg, e, xa, xb);
            c[e.a] += h / 2.0;
            c[e.b] += h / 2.0;
        }
    }
    for b in bearings {
        if let (Some(xi), Some(xj), Some(y)) = (est.x[b.i], est.x[b.j], est.yaw[b.i]) {
            let h = bearing_cost(cfg, b, xi, xj, y, &leveling[b.i]);
            c[b.i] += h / 2.0;
            c[b.j] += h / 2.0;
        }
    }
    c
}

/// A range term's robust cost (see [`refine`]).
pub(super) fn range_cost(cfg: &SolverConfig, e: &crate::model::network::Edge, xa: Vec3, xb: Vec3) -> f64 {
    let r = ((xb - xa).norm().max(1e-9) - e.range_m) / e.range_std_m;
    cfg.robust.range(r, cfg.robust_delta, cfg.one_sided(e)).0
}

/// A bearing term's robust cost (see [`refine`]).
pub(super) fn bearing_cost(cfg: &SolverConfig, b: &Obs, xi: Vec3, xj: Vec3, yaw: f64, leveling: &Mat3) -> f64 {
    let s = cfg.angle_weight.sqrt() / (b.range * b.std_rad).max(1e-3);
    let m = b.range * (rot_z(yaw) * leveling * b.u_body);
    cfg.robust.cost(((xj - xi - m) * s).norm(), b.delta)
}
