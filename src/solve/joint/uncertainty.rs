use super::objective::Accum;
use super::prelude::*;

impl LocalProblem {
    /// Per-node 1-sigma 3D uncertainty √tr Σᵢᵢ (rotations marginalised).
    pub(super) fn uncertainty(&self, st: &State, hold: &[bool], cfg: &SolverConfig) -> Vec<Option<f64>> {
        let n = self.net.node_count();
        let lay = self.layout(st, hold);
        let nv = lay.nv;
        let mut out = vec![None; n];
        for i in 0..n {
            if hold[i] && st.placed[i] {
                out[i] = Some(self.net.anchors.get(&i).map_or(0.0, |a| a.std_m));
            }
        }
        if nv == 0 {
            return out;
        }
        let mut acc = Accum::new(nv, n, self.net.edges.len());
        self.assemble(st, &lay, cfg, Some(&mut acc));
        let exact = nv / 3 <= cfg.exact_std_max_nodes;
        if exact {
            let mut h = acc.h.clone();
            for v in 0..nv {
                h.add(v, v, 1e-12);
            }
            if let Ok(ch) = h.factor() {
                let cols: Vec<usize> =
                    (0..n).filter(|&i| lay.pos[i] != usize::MAX).flat_map(|i| lay.pos[i]..lay.pos[i] + 3).collect();
                let mut var = vec![0.0; nv];
                for chunk in cols.chunks(64) {
                    let rhs: Vec<Vec<f64>> = chunk
                        .iter()
                        .map(|&c| {
                            let mut e = vec![0.0; nv];
                            e[c] = 1.0;
                            e
                        })
                        .collect();
                    for (k, col) in ch.solve_many(&rhs).into_iter().enumerate() {
                        var[chunk[k]] = col[chunk[k]];
                    }
                }
                for i in 0..n {
                    if lay.pos[i] != usize::MAX {
                        let s = lay.pos[i];
                        let t = var[s] + var[s + 1] + var[s + 2];
                        out[i] = (t.is_finite() && t >= 0.0).then(|| t.sqrt());
                    }
                }
                return out;
            }
        }
        for i in 0..n {
            if lay.pos[i] != usize::MAX {
                out[i] = acc.pos_blocks[i].try_inverse().map(|c| c.trace().max(0.0).sqrt());
            }
        }
        out
    }
}
