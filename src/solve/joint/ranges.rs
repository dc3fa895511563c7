use super::growth::{ranges_to_placed, solve_unit, Growth, Placed};
use super::prelude::*;

impl LocalProblem {
    /// Which nodes ranges alone can hold: `fixed` nodes (placed by angles) and anchors always,
    /// and every other node that keeps at least three neighbours in the set — the 3-core of
    /// the range graph, by repeated pruning. A node whose ranges all lead to nodes that are
    /// themselves not held is not localised (it would only be a guess).
    pub(super) fn range_core(&self, fixed: &[bool]) -> Vec<bool> {
        let n = self.net.node_count();
        let mut keep = vec![true; n];
        let held = |i: usize| fixed[i] || self.net.anchors.contains_key(&i);
        loop {
            let mut changed = false;
            for i in 0..n {
                if keep[i] && !held(i) && self.adj[i].iter().filter(|&&k| keep[self.net.edges[k].other(i)]).count() < 3
                {
                    keep[i] = false;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        keep
    }

    /// The range edges as SMACOF stress terms, weighted by inverse variance.
    pub(super) fn stress_edges(&self) -> Vec<StressEdge> {
        self.net
            .edges
            .iter()
            .map(|e| StressEdge { i: e.a, j: e.b, delta: e.range_m, weight: 1.0 / e.range_std_m.powi(2) })
            .collect()
    }

    /// Range-only start: SMACOF with anchors held.
    pub(super) fn init_smacof(&self, cfg: &SolverConfig) -> Option<State> {
        let n = self.net.node_count();
        let edges = self.stress_edges();
        let fixed = (0..n).map(|i| self.net.anchors.get(&i).map(|a| a.position)).collect();
        let p = StressProblem { n, dims: 3, edges, fixed, heights: None };
        let r = smacof(&p, &cfg.smacof, &[]).ok()?;
        let placed = self.range_core(&vec![false; n]);
        Some(State { x: r.positions, rot: vec![None; n], placed })
    }

    /// Places the nodes the angle equations did not reach: weighted SMACOF over the range
    /// edges with the already placed nodes held fixed and random starts for the others. A node
    /// with fewer than three ranges (and no angle) stays unplaced. Returns, for nodes left
    /// unplaced, how many range neighbours they have.
    pub(super) fn place_by_ranges(&self, st: &mut State, cfg: &SolverConfig) -> HashMap<usize, usize> {
        let n = self.net.node_count();
        let adj = &self.adj;
        let missing: Vec<usize> = (0..n).filter(|&i| !st.placed[i]).collect();
        if !missing.is_empty() {
            let edges = self.stress_edges();
            let fixed: Vec<Option<Vec3>> = (0..n)
                .map(|i| if st.placed[i] { Some(st.x[i]) } else { self.net.anchors.get(&i).map(|a| a.position) })
                .collect();
            let p = StressProblem { n, dims: 3, edges, fixed, heights: None };
            if let Ok(r) = smacof(&p, &cfg.smacof, &[]) {
                let keep = self.range_core(&st.placed);
                for &i in &missing {
                    if keep[i] {
                        st.x[i] = r.positions[i];
                        st.placed[i] = true;
                    }
                }
            }
        }
        let mut weak = HashMap::new();
        for i in 0..n {
            if !st.placed[i] {
                weak.insert(i, adj[i].len());
            }
        }
        weak
    }
}

/// Registers a rotation unit that has a single bearing link to the placed set: the link fixes
/// the unit up to its yaw θ about that link, `x_m(θ) = c + Rz(θ) w_m`, and a 1° grid search
/// over θ of the range residuals to placed nodes (at least two) picks the yaw.
pub(super) fn register_by_ranges(
    g: &Growth,
    nodes: &[usize],
    unit: usize,
    p: &Placed,
    strict: bool,
    ambiguous: &mut bool,
) -> Option<(Vec<Vec3>, f64, bool)> {
    let Growth { eqs, eqs_of, unit_of, .. } = *g;
    let Placed { x, placed, theta, yaw_known: unit_rot } = *p;
    // unit shape in its own frame (yaw 0), first node at the origin
    let shape = if nodes.len() > 1 {
        let none = vec![false; placed.len()];
        solve_unit(g, nodes, unit, false, &Placed { x, placed: &none, theta, yaw_known: unit_rot }, Some(nodes[0]))?.0
    } else {
        vec![Vec3::zeros()]
    };
    let local: HashMap<usize, usize> = nodes.iter().enumerate().map(|(k, &i)| (i, k)).collect();
    // the single link
    let link = nodes.iter().flat_map(|&i| eqs_of[i].iter().copied()).find(|&k| {
        let q = &eqs[k];
        let inside = |v: usize| unit_of[v] == unit;
        (inside(q.i) && !inside(q.j) && placed[q.j])
            || (!inside(q.i) && placed[q.i] && unit_rot[unit_of[q.i]] && inside(q.j))
    })?;
    let q = &eqs[link];
    // x_m(θ) = c + Rz(θ) w_m
    let (c, w): (Vec3, Vec<Vec3>) = if unit_of[q.i] == unit {
        let k = local[&q.i];
        (x[q.j], shape.iter().map(|s| s - shape[k] - q.v * q.r).collect())
    } else {
        let k = local[&q.j];
        let pk = x[q.i] + rot_z(theta[unit_of[q.i]]) * q.v * q.r;
        (pk, shape.iter().map(|s| s - shape[k]).collect())
    };
    let ranges = ranges_to_placed(g, nodes, unit, p);
    if ranges.len() < 2 {
        return Some((Vec::new(), 0.0, false));
    }
    let cost = |th: f64| -> f64 {
        let r = rot_z(th);
        ranges.iter().map(|(m, p, d, s)| 1.0 / s.powi(2) * (((c + r * w[*m]) - p).norm() - d).powi(2)).sum()
    };
    let grid: Vec<f64> = (0..360).map(|step| cost((step as f64).to_radians())).collect();
    let mut best = (f64::INFINITY, 0.0);
    for (step, &v) in grid.iter().enumerate() {
        if v < best.0 {
            best = (v, (step as f64).to_radians());
        }
    }
    // refuse an ambiguous yaw: another local minimum (≥ 20° away) almost as good
    let best_step = (best.1.to_degrees().round() as usize) % 360;
    let rival = (0..360)
        .filter(|&k| {
            let far =
                (k as i64 - best_step as i64).rem_euclid(360).min((best_step as i64 - k as i64).rem_euclid(360)) >= 20;
            far && grid[k] <= grid[(k + 359) % 360] && grid[k] <= grid[(k + 1) % 360]
        })
        .map(|k| grid[k])
        .fold(f64::INFINITY, f64::min);
    if strict && rival < 2.0 * best.0 + 1.0 {
        *ambiguous = true;
        return Some((Vec::new(), 0.0, false));
    }
    // golden-section refinement within ±1°
    let (mut lo, mut hi) = (best.1 - 1f64.to_radians(), best.1 + 1f64.to_radians());
    for _ in 0..30 {
        let m1 = lo + 0.382 * (hi - lo);
        let m2 = lo + 0.618 * (hi - lo);
        if cost(m1) < cost(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    let th = 0.5 * (lo + hi);
    let r = rot_z(th);
    Some((w.iter().map(|wm| c + r * wm).collect(), th, true))
}
