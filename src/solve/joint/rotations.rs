use super::prelude::*;

impl LocalProblem {
    /// Wahba update of every node's rotation from its own bearings at the current positions.
    pub(super) fn update_rotations(&self, st: &mut State, cfg: &SolverConfig, only_missing: bool) {
        let n = self.net.node_count();
        let mut pairs: Vec<Vec<BearingPair>> = vec![Vec::new(); n];
        for e in &self.net.edges {
            for (i, j, b) in [(e.a, e.b, e.bearing_ab), (e.b, e.a, e.bearing_ba)] {
                let Some(b) = b else { continue };
                if !st.placed[i] || !st.placed[j] {
                    continue;
                }
                let d = (st.x[j] - st.x[i]).normalize();
                pairs[i].push(BearingPair { u_body: b.u_body, d_world: d, weight: 1.0 / b.std_rad.powi(2) });
            }
        }
        for i in 0..n {
            if pairs[i].is_empty() || (only_missing && st.rot[i].is_some()) {
                continue;
            }
            let lev = self.net.attitude.contains_key(&i).then(|| self.net.leveling(i));
            // the rotation most bearings agree on, then two robust passes: reweight bearings by
            // their residual
            let floor = cfg.bearings.residual_floor_deg.to_radians();
            let mut r = wahba_consensus(&pairs[i], lev.as_ref(), floor);
            for _ in 0..2 {
                let Some(cur) = r else { break };
                let reweighted: Vec<BearingPair> = pairs[i]
                    .iter()
                    .map(|p| {
                        let s = (cur * p.u_body - p.d_world).norm() * p.weight.sqrt();
                        BearingPair {
                            weight: p.weight * cfg.angle_robust.weight(s, cfg.angle_robust_delta.max(1.0)),
                            ..*p
                        }
                    })
                    .collect();
                r = wahba(&reweighted, lev.as_ref());
            }
            if r.is_some() {
                st.rot[i] = r;
            }
        }
    }
}
