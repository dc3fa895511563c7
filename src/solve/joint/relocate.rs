use super::prelude::*;

impl LocalProblem {
    /// Local cost of node `i` at position `p`: its ranges and the bearings its neighbours
    /// (with known rotations) measured of it. Its own bearings are left out: if the node is
    /// misplaced its rotation is suspect too, and it is re-estimated after a move.
    pub(super) fn node_cost(&self, st: &State, adj: &[Vec<usize>], i: usize, p: &Vec3, cfg: &SolverConfig) -> f64 {
        let mut c = 0.0;
        for &k in &adj[i] {
            let e = &self.net.edges[k];
            let j = e.other(i);
            if !st.placed[j] {
                continue;
            }
            let d = (p - st.x[j]).norm();
            c += cfg.robust.range((d - e.range_m) / e.range_std_m, cfg.robust_delta, cfg.one_sided(e)).0;
            if cfg.range_only {
                continue;
            }
            if let (Some(b), Some(r)) = (e.bearing_from(j), st.rot[j]) {
                let u = (p - st.x[j]) / d.max(1e-9);
                c += cfg.angle_robust.cost(((u - r * b.u_body) / b.std_rad).norm(), cfg.angle_robust_delta);
            }
        }
        c
    }

    /// Moves grossly misplaced nodes: for each free node, candidate positions on the range
    /// sphere of each placed neighbour (26 directions) and the points the neighbours' bearings
    /// imply, each polished by a few Gauss–Newton steps on the node's local cost; the node moves
    /// when the best candidate cuts its local cost by more than half. Returns how many moved.
    pub(super) fn relocate(&self, st: &mut State, hold: &[bool], cfg: &SolverConfig) -> usize {
        let n = self.net.node_count();
        let adj = &self.adj;
        let mut dirs: Vec<Vec3> = Vec::with_capacity(26);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if (dx, dy, dz) != (0, 0, 0) {
                        dirs.push(Vec3::new(dx as f64, dy as f64, dz as f64).normalize());
                    }
                }
            }
        }
        let mut moved = 0;
        for i in 0..n {
            if !st.placed[i] || hold[i] || adj[i].len() < 2 {
                continue;
            }
            let current = self.node_cost(st, adj, i, &st.x[i], cfg);
            let mut cands: Vec<Vec3> = Vec::new();
            for &k in &adj[i] {
                let e = &self.net.edges[k];
                let j = e.other(i);
                if !st.placed[j] {
                    continue;
                }
                if let (Some(b), Some(r)) = (e.bearing_from(j), st.rot[j]) {
                    cands.push(st.x[j] + r * b.u_body * e.range_m);
                }
                cands.extend(dirs.iter().map(|d| st.x[j] + d * e.range_m));
            }
            let mut best = (current, st.x[i]);
            for c0 in cands {
                let p = self.polish(st, adj, i, c0, cfg);
                let v = self.node_cost(st, adj, i, &p, cfg);
                if v < best.0 {
                    best = (v, p);
                }
            }
            if best.0 < 0.5 * current && (best.1 - st.x[i]).norm() > 1e-6 {
                st.x[i] = best.1;
                if !cfg.range_only {
                    st.rot[i] = None; // re-estimated from its bearings
                }
                moved += 1;
            }
        }
        moved
    }

    /// A few damped Gauss–Newton steps on one node's position (ranges only, then the cost
    /// decides between candidates).
    pub(super) fn polish(&self, st: &State, adj: &[Vec<usize>], i: usize, mut p: Vec3, cfg: &SolverConfig) -> Vec3 {
        for _ in 0..8 {
            let mut h = Mat3::identity() * 1e-6;
            let mut g = Vec3::zeros();
            for &k in &adj[i] {
                let e = &self.net.edges[k];
                let j = e.other(i);
                if !st.placed[j] {
                    continue;
                }
                let v = p - st.x[j];
                let d = v.norm().max(1e-9);
                let u = v / d;
                let res = (d - e.range_m) / e.range_std_m;
                let w = cfg.robust.range(res, cfg.robust_delta, cfg.one_sided(e)).1 / e.range_std_m.powi(2);
                h += w * u * u.transpose();
                g += w * u * (d - e.range_m);
            }
            let Some(hi) = (h + Mat3::identity() * (1e-3 * h.trace())).try_inverse() else { break };
            let step = hi * g;
            p -= step;
            if step.norm() < 1e-6 {
                break;
            }
        }
        p
    }
}
