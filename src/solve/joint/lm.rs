//! Levenberg–Marquardt over a subgraph's positions, alternating with its rotations (Wahba) and
//! the relocation of grossly misplaced nodes.

use super::objective::{Accum, Layout};
use super::prelude::*;

impl LocalProblem {
    pub(super) fn apply_step(&self, st: &mut State, lay: &Layout, step: &[f64]) {
        for i in 0..self.net.node_count() {
            if lay.pos[i] != usize::MAX {
                let s = lay.pos[i];
                st.x[i] += Vec3::new(step[s], step[s + 1], step[s + 2]);
            }
            if lay.rot[i] != usize::MAX {
                let s = lay.rot[i];
                if let Some(r) = st.rot[i] {
                    st.rot[i] = Some(if lay.rot_full[i] {
                        r * nalgebra::Rotation3::new(Vec3::new(step[s], step[s + 1], step[s + 2])).into_inner()
                    } else {
                        rot_z(step[s]) * r
                    });
                }
            }
        }
    }

    /// Marquardt-damped Gauss–Newton on positions and rotations jointly.
    /// Returns (initial cost, final cost, iterations, how it ended).
    pub(super) fn levenberg_marquardt(
        &self,
        st: &mut State,
        hold: &[bool],
        cfg: &SolverConfig,
    ) -> (f64, f64, usize, Option<RefinementEnd>) {
        let lay = self.layout(st, hold);
        let nv = lay.nv;
        let mut cost = self.assemble(st, &lay, cfg, None);
        let initial = cost;
        if nv == 0 {
            return (cost, cost, 0, None);
        }
        let mut end = RefinementEnd::Stalled;
        let mut lambda = 1e-3;
        let mut iters = 0;
        let mut symbolic = None;
        for _ in 0..cfg.max_iterations {
            iters += 1;
            let mut acc = Accum::new(nv, self.net.node_count(), self.net.edges.len());
            self.assemble(st, &lay, cfg, Some(&mut acc));
            let mean_diag = acc.diag.iter().sum::<f64>() / nv as f64;
            let mut improved = false;
            for _attempt in 0..10 {
                let mut hd = acc.h.clone();
                for (v, &dv) in acc.diag.iter().enumerate() {
                    hd.add(v, v, lambda * dv.max(1e-6 * mean_diag) + 1e-12);
                }
                let Ok(ch) = hd.factor_cached(&mut symbolic) else {
                    lambda *= 10.0;
                    continue;
                };
                let step = ch.solve(&acc.g.iter().map(|v| -v).collect::<Vec<_>>());
                let (old_x, old_r) = (st.x.clone(), st.rot.clone());
                self.apply_step(st, &lay, &step);
                let new_cost = self.assemble(st, &lay, cfg, None);
                if new_cost.is_finite() && new_cost < cost {
                    let rel = (cost - new_cost) / cost.max(1e-300);
                    cost = new_cost;
                    lambda = (lambda / 10.0).max(1e-9);
                    // converged only when the cost stalls *and* nothing moves: along a weakly
                    // determined direction the cost is flat while positions still drift
                    let max_step = step.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                    improved = rel > cfg.relative_tolerance || max_step > cfg.step_tolerance_m;
                    if !improved {
                        end = RefinementEnd::Converged;
                    } else if iters == cfg.max_iterations {
                        let median_step_m = RefinementEnd::median_step(&step, &lay.pos);
                        end = RefinementEnd::IterationCap { iterations: iters, median_step_m };
                    }
                    break;
                }
                st.x = old_x;
                st.rot = old_r;
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        (initial, cost, iters, Some(end))
    }

    /// Joint LM rounds (filling in unknown rotations before each), then relocation sweeps.
    /// Returns the final cost.
    pub(super) fn refine(
        &self,
        st: &mut State,
        hold: &[bool],
        cfg: &SolverConfig,
        has_angles: bool,
        k: usize,
        report: &mut ComponentReport,
    ) -> f64 {
        let rounds = if has_angles { cfg.outer_rounds.max(1) } else { 1 };
        let mut final_cost = f64::INFINITY;
        for round in 0..rounds {
            if has_angles {
                self.update_rotations(st, cfg, true);
            }
            let lm = self.levenberg_marquardt(st, hold, cfg);
            tracing::debug!(start = k, round, initial = lm.0, final_cost = lm.1, iterations = lm.2, "LM round");
            if round == 0 && report.initial_cost == 0.0 {
                report.initial_cost = lm.0;
            }
            final_cost = lm.1;
            report.lm_iterations += lm.2;
            report.refinement = lm.3.or(report.refinement);
        }
        for _sweep in 0..cfg.relocation_sweeps {
            let moved = self.relocate(st, hold, cfg);
            tracing::debug!(start = k, moved, "relocation sweep");
            if moved == 0 {
                break;
            }
            if has_angles {
                self.update_rotations(st, cfg, true);
            }
            let lm = self.levenberg_marquardt(st, hold, cfg);
            final_cost = lm.1;
            report.lm_iterations += lm.2;
            report.refinement = lm.3.or(report.refinement);
        }
        if has_angles && st.rot.iter().zip(&st.placed).any(|(r, &p)| p && r.is_none()) {
            self.update_rotations(st, cfg, true);
            final_cost = self.cost(st, hold, cfg);
        }
        final_cost
    }
}
