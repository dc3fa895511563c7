use super::prelude::*;
use super::terms::Block;

/// The union of the patterns of a solve's normal equations and of the last one's may have at
/// most this many entries per entry of its own for the last analysis to be reused.
pub(super) const ANALYSIS_SLACK: f64 = 1.25;

/// A refinement reuses the last analysis when the pattern lacks at most this share of its
/// entries (bearings that appeared since), compensated on the diagonal ([`Analysis`]). On the
/// campus leader's rounds (≈ 60,000 entries) it lacks 30 (median), 60 at most, and 9 in 10
/// solves reuse the analysis (with 0.5 % the lacking entries slowed a one-off solve's
/// convergence measurably; with none, a third of them did).
pub(super) const ANALYSIS_DROP: f64 = 0.001;

/// The ordering and symbolic factorisation of the last refinement's normal equations, kept
/// for the next solve of a network that changes little (a leader's round after round, see
/// [`solve_warm_reusing`]; at 1,000 nodes the analysis is ≈ 5 ms of a ≈ 15 ms solve). The next
/// refinement reuses it when its own pattern lacks at most [`ANALYSIS_DROP`] of its entries
/// (bearings that appeared since); otherwise it analyses the union of both while that has at
/// most [`ANALYSIS_SLACK`] times its own entries (links that come and go between rounds then
/// cost no new analysis), else its own pattern. Entries the pattern has and the system not are
/// explicit zeros (the same matrix); entries the system has and the pattern not move to the
/// diagonal (a damped Newton step with the exact gradient: a sequence of warm solves still
/// converges to the same optimum, test
/// `a_sequence_of_solves_reuses_its_analysis_and_converges_as_fresh_solves`).
///
/// A sequence's solves lay their variables out by node id, each placed node with a yaw
/// estimate keeping its yaw variable even in a round without its own bearings (it then only
/// carries the damping), so that the layout — and with it the pattern — does not shift with
/// the network's node order or with bearings that come and go. One-off solves
/// ([`Analysis::default`]) keep the network's order.
#[derive(Default)]
pub struct Analysis {
    pub(super) pattern: Option<crate::sparse::FixedPattern>,
    pub(super) by_id: bool,
    pub(super) reused: u64,
    pub(super) analysed: u64,
}

impl Analysis {
    /// For a sequence of solves of one network that changes little.
    pub fn for_sequence() -> Self {
        Self { by_id: true, ..Self::default() }
    }
    /// Refinements that reused the last analysis, and those that analysed their pattern (or
    /// its union with the last one).
    pub fn counts(&self) -> (u64, u64) {
        (self.reused, self.analysed)
    }
}

/// The refinement's normal equations in node blocks: the Hessian accumulates into one dense
/// 4×4 block per node and one per pair of nodes that share a residual (in a flat buffer), which
/// is gathered into a sparse lower triangle whose pattern — and symbolic analysis — is fixed for
/// the whole refinement (the residual blocks keep their structure from one iteration to the next).
pub(super) struct NodeSystem {
    /// node and slot (0–2 position, 3 yaw) of each variable
    pub(super) var_of: Vec<(usize, usize)>,
    /// per node, its place in the variable order
    pub(super) rank: Vec<usize>,
    /// per residual block, the index of its pair of nodes (`usize::MAX` when it touches one)
    pub(super) pair_of: Vec<usize>,
    pub(super) n: usize,
    pub(super) pairs: usize,
    /// per stored entry of the lower triangle, its source in the flat block buffer
    pub(super) gather: Vec<usize>,
    /// per entry some residual touches that the pattern lacks (see [`Analysis`]): its source in
    /// the flat block buffer and the diagonal entries of its row and column, which take its
    /// magnitude instead (the matrix factorised then dominates the true one: still positive
    /// definite, and its step a descent direction)
    pub(super) dropped: Vec<(usize, usize, usize)>,
    /// per variable, its diagonal entry among the stored ones
    pub(super) diagonal: Vec<usize>,
    pub(super) pattern: crate::sparse::FixedPattern,
    /// the pattern is the previous refinement's (see [`Analysis`])
    pub(super) reused: bool,
    /// the node and pair blocks, reused from one assembly to the next (tens of megabytes at
    /// 10⁵ nodes, which a fresh allocation would fault in page by page each iteration)
    pub(super) flat: Vec<f64>,
    /// the Hessian's values (pattern order) of the last assembly
    pub(super) values: Vec<f64>,
}

impl NodeSystem {
    pub(super) fn new(
        order: &[usize],
        dim: usize,
        xv: &[usize],
        yv: &[usize],
        bs: &[Block],
        previous: Option<crate::sparse::FixedPattern>,
        clock: &dyn Clock,
    ) -> Result<Self, crate::sparse::SparseError> {
        // nodes in variable order: `rank` is each node's place in it
        let n = order.len();
        let mut rank = vec![0; n];
        for (r, &i) in order.iter().enumerate() {
            rank[i] = r;
        }
        let mut var_of = vec![(0, 0); dim];
        for i in 0..n {
            if xv[i] != usize::MAX {
                for k in 0..3 {
                    var_of[xv[i] + k] = (i, k);
                }
            }
            if yv[i] != usize::MAX {
                var_of[yv[i]] = (i, 3);
            }
        }
        let mut index: std::collections::HashMap<(usize, usize), usize> = std::collections::HashMap::new();
        let mut neighbours: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n];
        // a block's pair of nodes repeats the last block's in the refinement's order (blocks
        // sorted by pair): only a new pair is looked up
        let mut last: Option<((usize, usize), usize)> = None;
        let pair_of: Vec<usize> = bs
            .iter()
            .map(|b| {
                let a = b.cols.first().map_or(usize::MAX, |c| var_of[c.0].0);
                let Some(o) = b.cols.iter().map(|c| var_of[c.0].0).find(|&o| o != a) else { return usize::MAX };
                let key = if rank[a] < rank[o] { (a, o) } else { (o, a) };
                if let Some((_, at)) = last.filter(|(k, _)| *k == key) {
                    return at;
                }
                let next = index.len();
                let at = *index.entry(key).or_insert_with(|| {
                    neighbours[key.0].push((key.1, next));
                    next
                });
                last = Some((key, at));
                at
            })
            .collect();
        let pairs = index.len();
        // which entries of each pair block some residual touches (a yaw meets only the peers
        // it bears on, never another yaw): storing only those keeps the yaws cheap to eliminate
        let mut used = vec![0u16; pairs];
        for (b, &pair) in bs.iter().zip(&pair_of) {
            if pair == usize::MAX {
                continue;
            }
            for &(vp, _) in b.cols.iter() {
                for &(vq, _) in b.cols.iter() {
                    let ((np, kp), (nq, kq)) = (var_of[vp], var_of[vq]);
                    if rank[np] < rank[nq] {
                        used[pair] |= 1 << (4 * kp + kq);
                    }
                }
            }
        }
        // each node's (slot, variable) pairs, in variable order
        let slots: Vec<Vec<(usize, usize)>> = (0..n)
            .map(|i| {
                let mut v = Vec::with_capacity(4);
                if xv[i] != usize::MAX {
                    v.extend((0..3).map(|k| (k, xv[i] + k)));
                }
                if yv[i] != usize::MAX {
                    v.push((3, yv[i]));
                }
                v
            })
            .collect();
        let mut col_ptr = Vec::with_capacity(dim + 1);
        let mut row_idx = Vec::new();
        let mut gather = Vec::new();
        let mut diagonal = vec![0; dim];
        col_ptr.push(0);
        for &a in order {
            let own = &slots[a];
            if own.is_empty() {
                continue;
            }
            neighbours[a].sort_unstable_by_key(|&(b, _)| rank[b]);
            for (c, &(ka, va)) in own.iter().enumerate() {
                for &(kb, vb) in &own[c..] {
                    if vb == va {
                        diagonal[va] = row_idx.len();
                    }
                    row_idx.push(vb);
                    gather.push(16 * rank[a] + 4 * ka + kb);
                }
                for &(b, pair) in &neighbours[a] {
                    for &(kb, vb) in &slots[b] {
                        if used[pair] & (1 << (4 * ka + kb)) == 0 {
                            continue;
                        }
                        row_idx.push(vb);
                        gather.push(16 * (n + pair) + 4 * ka + kb);
                    }
                }
                col_ptr.push(row_idx.len());
            }
        }
        let t = clock.now_s();
        let fresh = |col_ptr, row_idx| {
            let p = crate::sparse::FixedPattern::new(dim, col_ptr, row_idx);
            tracing::debug!(ms = clock.ms_since(t), "ordering and symbolic factorisation");
            p
        };
        // this system's entries placed in a pattern of `len` entries (`place`: an entry's index
        // there, `usize::MAX` when it lacks it): the gather (entries only the pattern has
        // gather the zero slot), the diagonal, and the entries it lacks (see [`Analysis`])
        let zero = 16 * (n + pairs);
        let place_in = |len: usize, place: &dyn Fn(usize) -> usize| {
            let mut sourced = vec![zero; len];
            let diagonal_there: Vec<usize> = diagonal.iter().map(|&d| place(d)).collect();
            let mut dropped = Vec::new();
            for c in 0..dim {
                for k in col_ptr[c]..col_ptr[c + 1] {
                    match place(k) {
                        usize::MAX => dropped.push((gather[k], diagonal_there[row_idx[k]], diagonal_there[c])),
                        there => sourced[there] = gather[k],
                    }
                }
            }
            (sourced, diagonal_there, dropped)
        };
        let (mut dropped, mut reused) = (Vec::new(), false);
        let pattern = match previous.filter(|p| p.dim() == dim) {
            None => fresh(col_ptr, row_idx)?,
            Some(p) => {
                let merged = crate::sparse::merge_patterns(dim, p.structure(), (&col_ptr, &row_idx));
                let missing = merged.row_idx.len() - p.len();
                if missing as f64 <= ANALYSIS_DROP * row_idx.len() as f64 {
                    let mut in_previous = vec![usize::MAX; merged.row_idx.len()];
                    for (k, &at) in merged.of_a.iter().enumerate() {
                        in_previous[at] = k;
                    }
                    (gather, diagonal, dropped) = place_in(p.len(), &|k| in_previous[merged.of_b[k]]);
                    reused = true;
                    tracing::debug!(
                        ms = clock.ms_since(t),
                        entries = p.len(),
                        missing,
                        "previous symbolic factorisation reused"
                    );
                    p
                } else if merged.row_idx.len() as f64 <= ANALYSIS_SLACK * row_idx.len() as f64 {
                    (gather, diagonal, _) = place_in(merged.row_idx.len(), &|k| merged.of_b[k]);
                    let p = crate::sparse::FixedPattern::new(dim, merged.col_ptr, merged.row_idx)?;
                    tracing::debug!(
                        ms = clock.ms_since(t),
                        "ordering and symbolic factorisation of the union with the previous"
                    );
                    p
                } else {
                    fresh(col_ptr, row_idx)?
                }
            }
        };
        Ok(Self {
            var_of,
            rank,
            pair_of,
            n,
            pairs,
            gather,
            dropped,
            diagonal,
            pattern,
            reused,
            flat: Vec::new(),
            values: Vec::new(),
        })
    }

    /// The Gauss–Newton Hessian (pattern order), gradient and diagonal at `bs` with IRLS weights.
    pub(super) fn assemble(&mut self, bs: &[Block], weight: impl Fn(&Block) -> f64) -> (Vec<f64>, Vec<f64>) {
        let dim = self.var_of.len();
        // one more slot, always zero: the source of entries only a previous pattern has
        let mut flat = std::mem::take(&mut self.flat);
        flat.clear();
        flat.resize(16 * (self.n + self.pairs) + 1, 0.0);
        let mut g = vec![0.0; dim];
        for (b, &pair) in bs.iter().zip(&self.pair_of) {
            let w = weight(b);
            // each column's node, slot and node rank, looked up once per block (not per entry)
            let mut slot = [(0usize, 0usize, 0usize); 7];
            for (p, &(vp, _)) in b.cols.iter().enumerate() {
                let (np, kp) = self.var_of[vp];
                slot[p] = (np, kp, self.rank[np]);
            }
            for (p, &(vp, cp)) in b.cols.iter().enumerate() {
                g[vp] += w * (0..b.rows).map(|r| cp[r] * b.e[r]).sum::<f64>();
                let (np, kp, rp) = slot[p];
                for (q, &(_, cq)) in b.cols[..=p].iter().enumerate() {
                    let hv = w * (0..b.rows).map(|r| cp[r] * cq[r]).sum::<f64>();
                    let (nq, kq, rq) = slot[q];
                    let at = if np == nq {
                        16 * rp + 4 * kp.min(kq) + kp.max(kq)
                    } else {
                        // pair block: column slot in the lower node, row slot in the higher
                        let (kc, kr) = if rp < rq { (kp, kq) } else { (kq, kp) };
                        16 * (self.n + pair) + 4 * kc + kr
                    };
                    flat[at] += hv;
                }
            }
        }
        let mut values = std::mem::take(&mut self.values);
        values.clear();
        values.extend(self.gather.iter().map(|&k| flat[k]));
        // split as d_r = |v|·s, d_c = |v|/s (d_r·d_c = v² keeps the matrix above the true one),
        // s = √(h_rr/h_cc): each diagonal grows by the same share, |v|/√(h_rr·h_cc)
        let compensation: Vec<(usize, usize, f64, f64)> = self
            .dropped
            .iter()
            .map(|&(source, row, col)| {
                let v = flat[source].abs();
                let s = (values[row].max(1e-300) / values[col].max(1e-300)).sqrt();
                (row, col, v * s, v / s)
            })
            .collect();
        for (row, col, dr, dc) in compensation {
            values[row] += dr;
            values[col] += dc;
        }
        let diag: Vec<f64> = self.diagonal.iter().map(|&k| values[k]).collect();
        self.flat = flat;
        self.values = values;
        (g, diag)
    }
}
