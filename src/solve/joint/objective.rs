//! The joint objective of one subgraph and its normal equations: the layout of the unknowns,
//! the range, bearing and heading residuals with their Jacobians, accumulated into the sparse
//! Gauss–Newton system (see the module docs of [`super`]).

use super::prelude::*;

impl LocalProblem {
    /// Variable layout of the joint problem: a 3-vector per free position, and per node with
    /// a rotation and bearings either a yaw (roll/pitch known or too few bearings) or a
    /// 3-vector on SO(3) (`R ← R·exp([φ]×)`). With fewer than two anchors the first such
    /// node's rotation is held (rotation gauge).
    pub(super) fn layout(&self, st: &State, hold: &[bool]) -> Layout {
        let n = self.net.node_count();
        let mut bearings = vec![0usize; n];
        for e in &self.net.edges {
            bearings[e.a] += usize::from(e.bearing_ab.is_some());
            bearings[e.b] += usize::from(e.bearing_ba.is_some());
        }
        let mut lay = Layout { pos: vec![usize::MAX; n], rot: vec![usize::MAX; n], rot_full: vec![false; n], nv: 0 };
        for i in 0..n {
            if st.placed[i] && !hold[i] {
                lay.pos[i] = lay.nv;
                lay.nv += 3;
            }
        }
        let mut gauge_held = self.net.anchors.len() >= 2;
        for i in 0..n {
            if !st.placed[i] || st.rot[i].is_none() || bearings[i] == 0 {
                continue;
            }
            if !gauge_held {
                gauge_held = true;
                continue;
            }
            lay.rot[i] = lay.nv;
            lay.rot_full[i] = !self.net.attitude.contains_key(&i) && bearings[i] >= 3;
            lay.nv += if lay.rot_full[i] { 3 } else { 1 };
        }
        lay
    }

    /// Robust cost at `st`; with `acc`, also the Gauss–Newton system `H`, gradient `g`, the
    /// diagonal of `H` and the per-node 3×3 position blocks.
    pub(super) fn assemble(&self, st: &State, lay: &Layout, cfg: &SolverConfig, mut acc: Option<&mut Accum>) -> f64 {
        let kernel = cfg.robust;
        let delta = cfg.robust_delta;
        let mut cost = 0.0;
        for e in &self.net.edges {
            if !st.placed[e.a] || !st.placed[e.b] {
                continue;
            }
            let v = st.x[e.b] - st.x[e.a];
            let d = v.norm().max(1e-9);
            let u = v / d;
            let res = (d - e.range_m) / e.range_std_m;
            let (c, w) = kernel.range(res, delta, cfg.one_sided(e));
            cost += c;
            if let Some(acc) = acc.as_deref_mut() {
                let jb = u / e.range_std_m;
                let mut blocks: Vec<JBlock> = Vec::with_capacity(2);
                for (node, sign) in [(e.b, 1.0), (e.a, -1.0)] {
                    if lay.pos[node] != usize::MAX {
                        blocks.push(JBlock::row(lay.pos[node], Some(node), &(jb * sign)));
                    }
                }
                acc.add(&blocks, &[res, 0.0, 0.0], 1, w);
            }
            if cfg.range_only {
                continue;
            }
            for (i, j, b) in [(e.a, e.b, e.bearing_ab), (e.b, e.a, e.bearing_ba)] {
                let (Some(b), Some(r)) = (b, st.rot[i]) else { continue };
                let v = st.x[j] - st.x[i];
                let d = v.norm().max(1e-9);
                let uhat = v / d;
                let sig = b.std_rad / cfg.angle_weight.max(1e-12).sqrt();
                let m = r * b.u_body;
                let err = (uhat - m) / sig;
                let s = err.norm();
                cost += cfg.angle_robust.cost(s, cfg.angle_robust_delta);
                if let Some(acc) = acc.as_deref_mut() {
                    let w = cfg.angle_robust.weight(s, cfg.angle_robust_delta);
                    let jp = (Mat3::identity() - uhat * uhat.transpose()) / (d * sig);
                    let mut blocks: Vec<JBlock> = Vec::with_capacity(3);
                    if lay.pos[j] != usize::MAX {
                        blocks.push(JBlock::mat(lay.pos[j], Some(j), &jp, 3));
                    }
                    if lay.pos[i] != usize::MAX {
                        blocks.push(JBlock::mat(lay.pos[i], Some(i), &(-jp), 3));
                    }
                    if lay.rot[i] != usize::MAX {
                        if lay.rot_full[i] {
                            // ∂(R exp([φ]×) u)/∂φ = −R [u]×, so ∂err/∂φ = R [u]× / σ
                            let jr = r * b.u_body.cross_matrix() / sig;
                            blocks.push(JBlock::mat(lay.rot[i], None, &jr, 3));
                        } else {
                            // ∂(Rz(δψ) R u)/∂δψ = e_z × m
                            let jr = Vec3::new(m.y, -m.x, 0.0) / sig;
                            let mut mm = Mat3::zeros();
                            mm.set_column(0, &jr);
                            blocks.push(JBlock::mat(lay.rot[i], None, &mm, 1));
                        }
                    }
                    acc.add(&blocks, &[err.x, err.y, err.z], 3, w);
                }
            }
        }
        for (i, a) in &self.net.anchors {
            if lay.pos[*i] == usize::MAX || a.std_m == 0.0 {
                continue;
            }
            let res = (st.x[*i] - a.position) / a.std_m;
            let s = res.norm();
            cost += kernel.cost(s, delta);
            if let Some(acc) = acc.as_deref_mut() {
                let w = kernel.weight(s, delta);
                let blocks = [JBlock::mat(lay.pos[*i], Some(*i), &(Mat3::identity() / a.std_m), 3)];
                acc.add(&blocks, &[res.x, res.y, res.z], 3, w);
            }
        }
        if !cfg.range_only {
            cost += self.heading_terms(st, lay, cfg, acc);
        }
        cost
    }

    /// Known headings (attitude `yaw_rad`) as relative yaw residuals: node `i`'s offset from its
    /// heading, `ψᵢ − ψ̂ᵢ`, should equal the reference node's (the lowest-index node with a
    /// heading and a rotation), so the headings hold the nodes' relative yaws whatever frame the
    /// solve is in. Yaw-parameterised nodes only.
    pub(super) fn heading_terms(
        &self,
        st: &State,
        lay: &Layout,
        cfg: &SolverConfig,
        mut acc: Option<&mut Accum>,
    ) -> f64 {
        let yaw_of = |i: usize| st.rot[i].map(|r| r[(1, 0)].atan2(r[(0, 0)]));
        let mut known: Vec<(usize, f64)> = self
            .net
            .heading
            .iter()
            .filter(|(&i, _)| st.placed[i] && !lay.rot_full[i])
            .filter_map(|(&i, &h)| yaw_of(i).map(|y| (i, crate::model::geometry::wrap_angle(y - h))))
            .collect();
        known.sort_by_key(|k| k.0);
        let Some(&(k, off_k)) = known.first() else { return 0.0 };
        let sig = crate::solve::orientation::HEADING_STD_RAD * 2f64.sqrt();
        let mut cost = 0.0;
        for &(i, off_i) in &known[1..] {
            let res = crate::model::geometry::wrap_angle(off_i - off_k) / sig;
            cost += cfg.robust.cost(res.abs(), cfg.robust_delta);
            if let Some(acc) = acc.as_deref_mut() {
                let w = cfg.robust.weight(res.abs(), cfg.robust_delta);
                let mut blocks: Vec<JBlock> = Vec::with_capacity(2);
                for (node, sign) in [(i, 1.0), (k, -1.0)] {
                    if lay.rot[node] != usize::MAX {
                        let mut m = Mat3::zeros();
                        m[(0, 0)] = sign / sig;
                        blocks.push(JBlock::mat(lay.rot[node], None, &m, 1));
                    }
                }
                acc.add(&blocks, &[res, 0.0, 0.0], 1, w);
            }
        }
        cost
    }

    pub(super) fn cost(&self, st: &State, hold: &[bool], cfg: &SolverConfig) -> f64 {
        let lay = self.layout(st, hold);
        self.assemble(st, &lay, cfg, None)
    }
}

/// Variable layout of the joint refinement.
pub(super) struct Layout {
    pub(super) pos: Vec<usize>,
    pub(super) rot: Vec<usize>,
    pub(super) rot_full: Vec<bool>,
    pub(super) nv: usize,
}

/// A Jacobian block: rows × `cols` entries at columns `start..start+cols`.
pub(super) struct JBlock {
    pub(super) start: usize,
    pub(super) cols: usize,
    pub(super) node: Option<usize>,
    pub(super) j: Mat3,
}

impl JBlock {
    pub(super) fn row(start: usize, node: Option<usize>, v: &Vec3) -> Self {
        let mut j = Mat3::zeros();
        j.set_row(0, &v.transpose());
        Self { start, cols: 3, node, j }
    }
    pub(super) fn mat(start: usize, node: Option<usize>, m: &Mat3, cols: usize) -> Self {
        Self { start, cols, node, j: *m }
    }
}

/// Normal-equation accumulator.
pub(super) struct Accum {
    pub(super) h: SymmetricBuilder,
    pub(super) g: Vec<f64>,
    pub(super) diag: Vec<f64>,
    pub(super) pos_blocks: Vec<Mat3>,
}

impl Accum {
    pub(super) fn new(nv: usize, nodes: usize, edges: usize) -> Self {
        Self {
            h: SymmetricBuilder::with_capacity(nv, edges * 60),
            g: vec![0.0; nv],
            diag: vec![0.0; nv],
            pos_blocks: vec![Mat3::zeros(); nodes],
        }
    }
    /// Adds `w · JᵀJ` and `w · Jᵀe` for one residual of `rows` rows.
    pub(super) fn add(&mut self, blocks: &[JBlock], e: &[f64; 3], rows: usize, w: f64) {
        for (ia, a) in blocks.iter().enumerate() {
            for c in 0..a.cols {
                let mut gv = 0.0;
                for r in 0..rows {
                    gv += a.j[(r, c)] * e[r];
                }
                self.g[a.start + c] += w * gv;
            }
            for b in &blocks[..=ia] {
                for ca in 0..a.cols {
                    let cb_max = if std::ptr::eq(a, b) { ca + 1 } else { b.cols };
                    for cb in 0..cb_max {
                        let mut v = 0.0;
                        for r in 0..rows {
                            v += a.j[(r, ca)] * b.j[(r, cb)];
                        }
                        // always added, zero or not: a stable pattern lets LM reuse the symbolic
                        // factorisation
                        self.h.add(a.start + ca, b.start + cb, w * v);
                        if std::ptr::eq(a, b) && ca == cb {
                            self.diag[a.start + ca] += w * v;
                        }
                    }
                }
            }
            if let Some(node) = a.node {
                if a.cols == 3 {
                    let jt = a.j.rows(0, rows).into_owned();
                    self.pos_blocks[node] += w * jt.transpose() * jt;
                }
            }
        }
    }
}
