//! The levelled path's state, shared by its stages: the usable bearings, the estimate as the
//! stages leave it, and the connected components.

use crate::model::geometry::Vec3;
use crate::model::network::Network;
use crate::solve::config::SolverConfig;
use petgraph::unionfind::UnionFind;

/// One usable bearing: observer `i` sees peer `j` along `u_body` (its body frame).
#[derive(Clone, Copy)]
pub(super) struct Obs {
    pub(super) i: usize,
    pub(super) j: usize,
    pub(super) u_body: Vec3,
    pub(super) range: f64,
    pub(super) std_rad: f64,
    /// The robust kernel's threshold for it (σ): [`LargeConfig::los_angle_delta`] or `robust_delta`.
    pub(super) delta: f64,
}

/// Every usable bearing of `net`, each end's, with its kernel threshold: a link no report
/// flagged NLOS takes [`LargeConfig::los_angle_delta`] when set, the rest `robust_delta`.
pub(super) fn bearing_obs(net: &Network, cfg: &SolverConfig) -> Vec<Obs> {
    net.edges
        .iter()
        .flat_map(|e| {
            let delta = match cfg.large.los_angle_delta {
                Some(d) if e.nlos_reports == 0 => d,
                _ => cfg.angle_robust_delta,
            };
            [(e.a, e.b, e.bearing_ab), (e.b, e.a, e.bearing_ba)].into_iter().filter_map(move |(i, j, b)| {
                b.map(|b| Obs { i, j, u_body: b.u_body, range: e.range_m, std_rad: b.std_rad, delta })
            })
        })
        .collect()
}

/// Positions and yaws as the stages leave them.
pub(super) struct Estimate {
    pub(super) x: Vec<Option<Vec3>>,
    /// Yaw (world) per oriented node; the rotation is `Rz(yaw)·leveling`.
    pub(super) yaw: Vec<Option<f64>>,
    /// Held by the gauge: position, yaw.
    pub(super) hold_x: Vec<bool>,
    pub(super) hold_yaw: Vec<bool>,
}

/// Connected components over the edges; `usize::MAX` for nodes without an edge.
pub(crate) fn components(net: &Network) -> (Vec<usize>, usize) {
    let n = net.node_count();
    let mut uf = UnionFind::<usize>::new(n);
    let mut degree = vec![0usize; n];
    for e in &net.edges {
        uf.union(e.a, e.b);
        degree[e.a] += 1;
        degree[e.b] += 1;
    }
    let labels = uf.into_labeling();
    let mut id = vec![usize::MAX; n];
    let mut of = vec![usize::MAX; n];
    let mut count = 0;
    for i in 0..n {
        if degree[i] == 0 {
            continue;
        }
        let r = labels[i];
        if id[r] == usize::MAX {
            id[r] = count;
            count += 1;
        }
        of[i] = id[r];
    }
    (of, count)
}
