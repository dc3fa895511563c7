//! Weighted SMACOF (stress majorisation) with fixed anchors and random starts — the method of
//! Corbalán et al. for anchor self-localisation, and swarmloc's range-only baseline.
//!
//! Stress `σ(X) = Σ_{(i,j)} w_ij (‖xᵢ − xⱼ‖ − δ_ij)²`. With `V = Σ w_ij (eᵢ − eⱼ)(eᵢ − eⱼ)ᵀ` and
//! `B(Z)_ij = −w_ij δ_ij / ‖zᵢ − zⱼ‖`, `B_ii = −Σ_j B_ij`, the Guttman update minimises the
//! majoriser over the free rows with the fixed rows F held: `V_ff X_f = (B(Z) Z)_f − V_fF X_F`.
//! `V_ff` does not change between iterations, so it is factorised once (sparse Cholesky) and
//! each iteration costs O(edges). Without anchors the first node is held (translation gauge),
//! which leaves the minimiser set unchanged. `dims = 2` solves in the plane with every node's z
//! given (the caller projects slant ranges with known heights).

use crate::model::geometry::Vec3;
use crate::sparse::{SparseError, SymmetricBuilder};
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SmacofConfig {
    pub starts: usize,
    pub max_iterations: usize,
    /// Stop when the relative stress decrease falls below this.
    pub tolerance: f64,
    pub seed: u64,
}

impl Default for SmacofConfig {
    fn default() -> Self {
        Self { starts: 16, max_iterations: 500, tolerance: 1e-7, seed: 1 }
    }
}

#[derive(Clone, Debug)]
pub struct StressEdge {
    pub i: usize,
    pub j: usize,
    pub delta: f64,
    pub weight: f64,
}

#[derive(Clone, Debug)]
pub struct StressProblem {
    pub n: usize,
    pub dims: usize,
    pub edges: Vec<StressEdge>,
    /// Known positions held fixed.
    pub fixed: Vec<Option<Vec3>>,
    /// For `dims = 2`: each node's known z.
    pub heights: Option<Vec<f64>>,
}

#[derive(Clone, Debug)]
pub struct SmacofResult {
    pub positions: Vec<Vec3>,
    pub stress: f64,
    pub iterations: usize,
    pub best_start: usize,
    pub stress_per_start: Vec<f64>,
}

impl StressProblem {
    pub fn stress(&self, x: &[Vec3]) -> f64 {
        self.edges.iter().map(|e| e.weight * (self.dist(x, e.i, e.j) - e.delta).powi(2)).sum()
    }
    fn dist(&self, x: &[Vec3], i: usize, j: usize) -> f64 {
        let d = x[i] - x[j];
        if self.dims == 2 {
            d.xy().norm()
        } else {
            d.norm()
        }
    }
}

/// Runs `cfg.starts` random starts in parallel (deterministic per seed) and keeps the lowest
/// stress. `extra_starts` are tried too (e.g. a warm start).
pub fn smacof(p: &StressProblem, cfg: &SmacofConfig, extra_starts: &[Vec<Vec3>]) -> Result<SmacofResult, SparseError> {
    let mut fixed = p.fixed.clone();
    if fixed.iter().all(Option::is_none) && p.n > 0 {
        fixed[0] = Some(Vec3::zeros());
    }
    let free: Vec<usize> = (0..p.n).filter(|&i| fixed[i].is_none()).collect();
    let mut slot = vec![usize::MAX; p.n];
    for (k, &i) in free.iter().enumerate() {
        slot[i] = k;
    }
    let mut vb = SymmetricBuilder::new(free.len());
    for e in &p.edges {
        let (si, sj) = (slot[e.i], slot[e.j]);
        if si != usize::MAX {
            vb.add(si, si, e.weight);
        }
        if sj != usize::MAX {
            vb.add(sj, sj, e.weight);
        }
        if si != usize::MAX && sj != usize::MAX {
            vb.add(si, sj, -e.weight);
        }
    }
    for k in 0..free.len() {
        vb.add(k, k, 1e-12); // isolated free nodes stay where they are instead of failing
    }
    let chol = vb.factor()?;
    // scale of the random box: anchors' extent, or mean range × n^(1/d)
    let mean_delta = p.edges.iter().map(|e| e.delta).sum::<f64>() / p.edges.len().max(1) as f64;
    let side = mean_delta * (p.n as f64).powf(1.0 / p.dims as f64);
    let anchors: Vec<Vec3> = fixed.iter().flatten().copied().collect();
    let (lo, hi) = if anchors.len() >= 2 {
        let mut lo = anchors[0];
        let mut hi = anchors[0];
        for a in &anchors {
            lo = lo.inf(a);
            hi = hi.sup(a);
        }
        (lo, hi)
    } else {
        let c = anchors.first().copied().unwrap_or_else(Vec3::zeros);
        (c - Vec3::repeat(side / 2.0), c + Vec3::repeat(side / 2.0))
    };
    let init_for = |s: usize| -> Vec<Vec3> {
        if s < extra_starts.len() {
            return extra_starts[s].clone();
        }
        let mut rng =
            rand::rngs::StdRng::seed_from_u64(cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(s as u64));
        (0..p.n)
            .map(|i| {
                if let Some(f) = fixed[i] {
                    return f;
                }
                let mut v = Vec3::zeros();
                for d in 0..3 {
                    let (a, b) = (lo[d], hi[d].max(lo[d] + 1e-3));
                    v[d] = rng.random_range(a..b);
                }
                if p.dims == 2 {
                    v.z = p.heights.as_ref().map_or(0.0, |h| h[i]);
                }
                v
            })
            .collect()
    };
    let total = extra_starts.len() + cfg.starts.max(1);
    let runs: Vec<(Vec<Vec3>, f64, usize)> =
        (0..total).into_par_iter().map(|s| run_one(p, &fixed, &free, &slot, &chol, init_for(s), cfg)).collect();
    let stress_per_start: Vec<f64> = runs.iter().map(|r| r.1).collect();
    let (best_start, best) = runs
        .into_iter()
        .enumerate()
        .min_by(|a, b| a.1 .1.total_cmp(&b.1 .1))
        .ok_or(SparseError::NotPositiveDefinite)?;
    Ok(SmacofResult { positions: best.0, stress: best.1, iterations: best.2, best_start, stress_per_start })
}

fn run_one(
    p: &StressProblem,
    fixed: &[Option<Vec3>],
    free: &[usize],
    slot: &[usize],
    chol: &crate::sparse::Cholesky,
    mut x: Vec<Vec3>,
    cfg: &SmacofConfig,
) -> (Vec<Vec3>, f64, usize) {
    let dims = p.dims;
    let mut stress = p.stress(&x);
    let mut iters = 0;
    for it in 0..cfg.max_iterations {
        iters = it + 1;
        let mut rhs = vec![vec![0.0; free.len()]; dims];
        for e in &p.edges {
            let d = p.dist(&x, e.i, e.j);
            let bij = if d > 1e-12 { e.weight * e.delta / d } else { 0.0 };
            let diff = x[e.i] - x[e.j];
            let (si, sj) = (slot[e.i], slot[e.j]);
            for c in 0..dims {
                if si != usize::MAX {
                    rhs[c][si] += bij * diff[c];
                    if let Some(fj) = fixed[e.j] {
                        rhs[c][si] += e.weight * fj[c];
                    }
                }
                if sj != usize::MAX {
                    rhs[c][sj] -= bij * diff[c];
                    if let Some(fi) = fixed[e.i] {
                        rhs[c][sj] += e.weight * fi[c];
                    }
                }
            }
        }
        let sol = chol.solve_many(&rhs);
        for (k, &i) in free.iter().enumerate() {
            for c in 0..dims {
                x[i][c] = sol[c][k];
            }
        }
        let new = p.stress(&x);
        let done = (stress - new).abs() <= cfg.tolerance * stress.max(1e-300);
        stress = new;
        if done {
            break;
        }
    }
    (x, stress, iters)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact distances on a small 3D layout with 4 known anchors: SMACOF recovers it.
    #[test]
    fn recovers_exact_layout_with_anchors() {
        let pts = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(10.0, 0.0, 1.0),
            Vec3::new(0.0, 10.0, 2.0),
            Vec3::new(10.0, 10.0, 5.0),
            Vec3::new(3.0, 4.0, 1.5),
            Vec3::new(7.0, 2.0, 3.0),
            Vec3::new(5.0, 8.0, 0.5),
        ];
        let mut edges = Vec::new();
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                edges.push(StressEdge { i, j, delta: (pts[i] - pts[j]).norm(), weight: 1.0 });
            }
        }
        let fixed = (0..pts.len()).map(|i| (i < 4).then_some(pts[i])).collect();
        let p = StressProblem { n: pts.len(), dims: 3, edges, fixed, heights: None };
        let r = smacof(&p, &SmacofConfig { starts: 8, max_iterations: 3000, tolerance: 1e-12, seed: 3 }, &[]).unwrap();
        for i in 0..pts.len() {
            assert!((r.positions[i] - pts[i]).norm() < 1e-3, "node {i}: {:?}", r.positions[i]);
        }
        assert!(r.stress < 1e-6);
    }
}
