//! Sparse symmetric positive-definite systems `H x = b`, assembled from triplets and solved by
//! faer's supernodal sparse Cholesky (AMD ordering). Only the lower triangle is stored.
//! [`FixedPattern::inverse_diagonal`] reads the diagonal of `H⁻¹` off the factor (selected
//! inversion), for the large path's per-node uncertainty.

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{Argsort, Pair, SparseColMat, SymbolicSparseColMat, Triplet};
use faer::{Mat, Side};

/// Accumulates the lower triangle of a symmetric matrix; duplicates are summed.
#[derive(Clone, Debug, Default)]
pub struct SymmetricBuilder {
    n: usize,
    entries: Vec<Triplet<usize, usize, f64>>,
}

/// Why a factorisation failed (matrix not positive definite: an unconstrained gauge).
#[derive(Debug, thiserror::Error)]
pub enum SparseError {
    #[error("sparse matrix assembly failed: {0}")]
    Assembly(String),
    #[error("matrix is not positive definite (an unconstrained degree of freedom)")]
    NotPositiveDefinite,
}

impl SymmetricBuilder {
    pub fn new(n: usize) -> Self {
        Self { n, entries: Vec::new() }
    }
    pub fn with_capacity(n: usize, cap: usize) -> Self {
        Self { n, entries: Vec::with_capacity(cap) }
    }
    pub fn dim(&self) -> usize {
        self.n
    }
    /// Adds `v` at `(r, c)` and, implicitly, at `(c, r)`.
    pub fn add(&mut self, r: usize, c: usize, v: f64) {
        let (r, c) = if r >= c { (r, c) } else { (c, r) };
        self.entries.push(Triplet::new(r, c, v));
    }
    /// Adds a dense symmetric `k×k` block `m` at rows/cols `idx` (only `m`'s lower part read).
    pub fn add_block(&mut self, idx: &[usize], m: &[f64]) {
        let k = idx.len();
        for a in 0..k {
            for b in 0..=a {
                self.add(idx[a], idx[b], m[a * k + b]);
            }
        }
    }
    pub fn factor(&self) -> Result<Cholesky, SparseError> {
        self.factor_cached(&mut None)
    }

    /// Like [`factor`](Self::factor), reusing the symbolic analysis (ordering, elimination
    /// tree) from `cache` when the sparsity pattern is unchanged, and storing it otherwise.
    pub fn factor_cached(&self, cache: &mut Option<SymbolicCache>) -> Result<Cholesky, SparseError> {
        let assembly = |e: String| SparseError::Assembly(e);
        // the same sequence of (row, col) as last time: reuse pattern, sort order and analysis
        let hit = cache.as_ref().is_some_and(|c| {
            c.pairs.len() == self.entries.len()
                && c.pairs.iter().zip(&self.entries).all(|(p, t)| p.0 == t.row && p.1 == t.col)
        });
        if !hit {
            let idx: Vec<Pair<usize, usize>> = self.entries.iter().map(|t| Pair::new(t.row, t.col)).collect();
            let (pattern, argsort) = SymbolicSparseColMat::<usize>::try_new_from_indices(self.n, self.n, &idx)
                .map_err(|e| assembly(format!("{e:?}")))?;
            let symbolic =
                SymbolicLlt::try_new(pattern.as_ref(), Side::Lower).map_err(|e| assembly(format!("{e:?}")))?;
            *cache = Some(SymbolicCache {
                pairs: self.entries.iter().map(|t| (t.row, t.col)).collect(),
                pattern,
                argsort,
                symbolic,
            });
        }
        let c = cache.as_ref().ok_or(SparseError::NotPositiveDefinite)?;
        let values: Vec<f64> = self.entries.iter().map(|t| t.val).collect();
        let mat = SparseColMat::<usize, f64>::new_from_argsort(c.pattern.clone(), &c.argsort, &values)
            .map_err(|e| assembly(format!("{e:?}")))?;
        let llt = Llt::try_new_with_symbolic(c.symbolic.clone(), mat.as_ref(), Side::Lower)
            .map_err(|_| SparseError::NotPositiveDefinite)?;
        Ok(Cholesky { llt, n: self.n })
    }
}

/// A symmetric matrix whose lower-triangle pattern is fixed and known up front (columns in
/// order, rows sorted within each column): the pattern, its symbolic analysis (AMD ordering),
/// the factor's storage and the workspace are built once; each factorisation then only takes
/// the values, in pattern order — no triplets, no sorting, no allocation.
///
/// The factor is kept in single precision: the factorisation is the refinement's dominant cost
/// at 10⁵ nodes and runs about 1.4× faster in `f32`, in half the memory. [`solve`](Self::solve)
/// solves with it as it is (relative error about the condition number times 10⁻⁷), which is
/// what a Levenberg–Marquardt step needs: the step is accepted on the cost, computed in `f64`.
/// [`solve_refined`](Self::solve_refined) recovers double-precision accuracy by iterative
/// refinement (the residual `b − H x` in `f64` against the values last factorised, solved again
/// with the single-precision factor), which converges while the condition number is well
/// below 1/ε₃₂ ≈ 10⁷ — the damped normal equations of the refinement are. On the
/// refinement, refined steps cost 0.07 s more an iteration at 10⁵ nodes and bought no
/// accuracy (docs/results/city-scale.md).
pub struct FixedPattern {
    pattern: SymbolicSparseColMat<usize>,
    /// the same lower triangle in the fill-reducing (AMD) order, which the symbolic analysis
    /// takes as it is: faer would otherwise permute the whole matrix before every numeric
    /// factorisation (≈ 0.1 s of 0.7 s at 10⁵ nodes)
    permuted: SymbolicSparseColMat<usize>,
    /// per stored entry of `pattern`, its place in `permuted`
    to_permuted: Vec<usize>,
    /// per variable, its place in the fill-reducing order
    rank: Vec<usize>,
    symbolic: faer::sparse::linalg::cholesky::SymbolicCholesky<usize>,
    factor: Vec<f32>,
    /// the values last factorised (`f64`, pattern order), for the refinement step's residual
    values: Vec<f64>,
    /// the last factorisation succeeded (a failed one leaves `factor` partly overwritten)
    factored: bool,
    /// the same values in `f32` in the fill-reducing order, reused between factorisations
    single: Vec<f32>,
    work: faer::dyn_stack::MemBuffer,
    n: usize,
}

impl FixedPattern {
    pub fn new(n: usize, col_ptr: Vec<usize>, row_idx: Vec<usize>) -> Result<Self, SparseError> {
        use faer::sparse::linalg::cholesky::{factorize_symbolic_cholesky, SymmetricOrdering};
        let assembly = |e: String| SparseError::Assembly(e);
        if col_ptr.len() != n + 1 || col_ptr.last() != Some(&row_idx.len()) {
            return Err(assembly(format!("pattern of {} columns has {} column pointers", n, col_ptr.len())));
        }
        if let Some(&r) = row_idx.iter().find(|&&r| r >= n) {
            return Err(assembly(format!("row {r} in a matrix of order {n}")));
        }
        let pattern = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        // the AMD ordering (as faer's own analysis would choose it), then the lower triangle
        // permuted into it once: entry (r, c) goes to (max, min) of their ranks
        let (mut fwd, mut rank) = (vec![0usize; n], vec![0usize; n]);
        {
            let mut mem = faer::dyn_stack::MemBuffer::new(faer::sparse::linalg::amd::order_maybe_unsorted_scratch::<
                usize,
            >(n, pattern.row_idx().len()));
            faer::sparse::linalg::amd::order_maybe_unsorted(
                &mut fwd,
                &mut rank,
                pattern.as_ref(),
                Default::default(),
                faer::dyn_stack::MemStack::new(&mut mem),
            )
            .map_err(|e| assembly(format!("{e:?}")))?;
        }
        let (cp, ri) = (pattern.col_ptr(), pattern.row_idx());
        // the analysis of an unpermuted (identity-ordered) matrix reads its upper triangle, the
        // numeric factorisation the lower one
        let ((lower_ptr, lower_rows), (upper_ptr, upper_rows), to_permuted) = permuted_triangles(cp, ri, &rank);
        let permuted = SymbolicSparseColMat::new_checked(n, n, lower_ptr, None, lower_rows);
        let upper = SymbolicSparseColMat::new_checked(n, n, upper_ptr, None, upper_rows);
        let symbolic =
            factorize_symbolic_cholesky(upper.as_ref(), Side::Upper, SymmetricOrdering::Identity, Default::default())
                .map_err(|e| assembly(format!("{e:?}")))?;
        let par = faer::Par::Seq;
        let work = faer::dyn_stack::MemBuffer::new(
            symbolic
                .factorize_numeric_llt_scratch::<f32>(par, Default::default())
                .or(symbolic.solve_in_place_scratch::<f32>(1, par)),
        );
        let factor = vec![0.0; symbolic.len_val()];
        let single = vec![0.0; to_permuted.len()];
        Ok(Self {
            pattern,
            permuted,
            to_permuted,
            rank,
            symbolic,
            factor,
            values: Vec::new(),
            factored: false,
            single,
            work,
            n,
        })
    }
    /// The order of the matrix.
    pub fn dim(&self) -> usize {
        self.n
    }
    /// Column pointers and row indices of the stored lower triangle.
    pub fn structure(&self) -> (&[usize], &[usize]) {
        (self.pattern.col_ptr(), self.pattern.row_idx())
    }
    /// Number of stored entries (the length the values must have).
    pub fn len(&self) -> usize {
        self.pattern.row_idx().len()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Entries of the Cholesky factor.
    pub fn factor_len(&self) -> usize {
        self.factor.len()
    }
    /// Factorises the matrix with these values (pattern order), replacing the last factor.
    /// The values are copied (into a buffer reused between factorisations) for the residual of
    /// [`solve_refined`](Self::solve_refined).
    pub fn factor(&mut self, values: &[f64]) -> Result<(), SparseError> {
        use faer::linalg::cholesky::llt::factor::LltRegularization;
        if values.len() != self.len() {
            return Err(SparseError::Assembly(format!("{} values for {} entries", values.len(), self.len())));
        }
        for (&v, &at) in values.iter().zip(&self.to_permuted) {
            self.single[at] = v as f32;
        }
        let mat = faer::sparse::SparseColMatRef::new(self.permuted.as_ref(), &self.single[..]);
        self.factored = false;
        self.symbolic
            .factorize_numeric_llt(
                &mut self.factor,
                mat,
                Side::Lower,
                LltRegularization::default(),
                faer::Par::Seq,
                faer::dyn_stack::MemStack::new(&mut self.work),
                Default::default(),
            )
            .map_err(|_| SparseError::NotPositiveDefinite)?;
        self.values.clear();
        self.values.extend_from_slice(values);
        self.factored = true;
        Ok(())
    }
    /// Solves with the last factor, refined in double precision (type docs): each step solves
    /// for the correction of the `f64` residual. Each step shrinks the error by about the
    /// relative size of its correction, so it stops once a correction is below 10⁻³ of the
    /// solution (leaving ~10⁻⁶; one step in practice) or after four steps.
    pub fn solve_refined(&mut self, b: &[f64]) -> Vec<f64> {
        let mut x = self.solve(b);
        for _ in 0..4 {
            let hx = self.multiply(&x);
            let r: Vec<f64> = b.iter().zip(&hx).map(|(b, h)| b - h).collect();
            let d = self.solve(&r);
            let (mut dd, mut xx) = (0.0, 0.0);
            for (x, d) in x.iter_mut().zip(&d) {
                *x += d;
                dd += d * d;
                xx += *x * *x;
            }
            if dd <= 1e-6 * xx {
                break;
            }
        }
        x
    }
    /// Solves with the last factor, in its single precision (type docs).
    pub fn solve(&mut self, b: &[f64]) -> Vec<f64> {
        let mut rhs = Mat::<f32>::zeros(self.n, 1);
        for (i, &r) in self.rank.iter().enumerate() {
            rhs[(r, 0)] = b[i] as f32;
        }
        faer::sparse::linalg::cholesky::LltRef::new(&self.symbolic, &self.factor).solve_in_place_with_conj(
            faer::Conj::No,
            rhs.as_mut(),
            faer::Par::Seq,
            faer::dyn_stack::MemStack::new(&mut self.work),
        );
        self.rank.iter().map(|&r| rhs[(r, 0)] as f64).collect()
    }
    /// The diagonal of the inverse of the matrix last factorised, per variable (pattern
    /// order): the selected inversion of the factor (Takahashi's recurrences), every entry of
    /// `H⁻¹` on the factor's pattern computed from the last panel of columns to the first, in
    /// `f64` from the single-precision factor (relative error about the condition number times
    /// 10⁻⁷, as the factor's). `None` unless the last factorisation succeeded, or if the
    /// factor's layout is not the one assumed (each column's diagonal entry first, the rows
    /// below a panel among those of the panels after it).
    pub fn inverse_diagonal(&self) -> Option<Vec<f64>> {
        if !self.factored {
            return None;
        }
        let panels = panels(&self.symbolic)?;
        let z = selected_inverse(&panels, &self.factor, self.n)?;
        let mut d = vec![0.0; self.n];
        for p in &panels {
            let (c, h) = (p.end - p.begin, p.height());
            for k in 0..c {
                d[p.begin + k] = z[p.offset + k * h + k];
            }
        }
        Some(self.rank.iter().map(|&r| d[r]).collect())
    }

    /// `H x` from the stored lower triangle of the values last factorised.
    fn multiply(&self, x: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; self.n];
        let (col_ptr, row_idx) = (self.pattern.col_ptr(), self.pattern.row_idx());
        for c in 0..self.n {
            for k in col_ptr[c]..col_ptr[c + 1] {
                let (r, v) = (row_idx[k], self.values[k]);
                y[r] += v * x[c];
                if r != c {
                    y[c] += v * x[r];
                }
            }
        }
        y
    }
}

/// A panel of the factor: columns `begin..end` (a supernode, or one column of a simplicial
/// factor) with the rows below them `rows` (ascending), stored column-major as a dense
/// `(end − begin + rows.len()) × (end − begin)` block from `offset`: the diagonal block's rows
/// first, then `rows`.
struct Panel<'a> {
    begin: usize,
    end: usize,
    rows: &'a [usize],
    offset: usize,
}

impl Panel<'_> {
    fn height(&self) -> usize {
        self.end - self.begin + self.rows.len()
    }
}

/// The factor's panels, from its symbolic structure.
fn panels(symbolic: &faer::sparse::linalg::cholesky::SymbolicCholesky<usize>) -> Option<Vec<Panel<'_>>> {
    use faer::sparse::linalg::cholesky::SymbolicCholeskyRaw;
    match symbolic.raw() {
        SymbolicCholeskyRaw::Supernodal(sn) => {
            let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
            let (rows, row_ptr, val_ptr, nnz) =
                (sn.row_idx(), sn.col_ptr_for_row_idx(), sn.col_ptr_for_val(), sn.nnz_per_super());
            Some(
                (0..sn.n_supernodes())
                    .map(|s| Panel {
                        begin: begin[s],
                        end: end[s],
                        rows: &rows[row_ptr[s]..row_ptr[s] + nnz[s]],
                        offset: val_ptr[s],
                    })
                    .collect(),
            )
        }
        SymbolicCholeskyRaw::Simplicial(sc) => {
            let (col_ptr, rows) = (sc.col_ptr(), sc.row_idx());
            (0..sc.ncols())
                .map(|j| {
                    let col = &rows[col_ptr[j]..col_ptr[j + 1]];
                    (col.first() == Some(&j)).then(|| Panel {
                        begin: j,
                        end: j + 1,
                        rows: &col[1..],
                        offset: col_ptr[j],
                    })
                })
                .collect()
        }
    }
}

/// Takahashi's recurrences over the panels, from the last: with `U = L_rs L_ss⁻¹`,
/// `Z_rs = −Z_rr U` and `Z_ss = (L_ss L_ssᵀ)⁻¹ − Uᵀ Z_rs`, where `Z_rr` (the rows below the
/// panel, a clique of the filled graph) lies in the panels after it, already inverted. Returns
/// `Z` in the factor's layout, or `None` where a row below a panel is missing from the panel
/// that owns its column.
fn selected_inverse(panels: &[Panel<'_>], factor: &[f32], n: usize) -> Option<Vec<f64>> {
    use faer::linalg::matmul::matmul;
    use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
    use faer::{Accum, Par};
    let mut panel_of = vec![0usize; n];
    for (k, p) in panels.iter().enumerate() {
        panel_of[p.begin..p.end].fill(k);
    }
    let mut z = vec![0.0f64; factor.len()];
    for p in panels.iter().rev() {
        let (c, r, h) = (p.end - p.begin, p.rows.len(), p.height());
        let at = |i: usize, j: usize| f64::from(factor[p.offset + j * h + i]);
        let l_ss = Mat::<f64>::from_fn(c, c, |i, j| if i >= j { at(i, j) } else { 0.0 });
        // Uᵀ = L_ss⁻ᵀ L_rsᵀ
        let mut ut = Mat::<f64>::from_fn(c, r, |i, j| at(c + j, i));
        solve_upper_triangular_in_place(l_ss.transpose(), ut.as_mut(), Par::Seq);
        // Z_rr, gathered column by column from the panel that owns each column
        let mut z_rr = Mat::<f64>::zeros(r, r);
        for jj in 0..r {
            let j = p.rows[jj];
            let t = &panels[panel_of[j]];
            let (ct, ht) = (t.end - t.begin, t.height());
            let column = t.offset + (j - t.begin) * ht;
            let mut q = 0;
            for ii in jj..r {
                let i = p.rows[ii];
                let local = if i < t.end {
                    i - t.begin
                } else {
                    while *t.rows.get(q)? < i {
                        q += 1;
                    }
                    if t.rows[q] != i {
                        return None;
                    }
                    ct + q
                };
                let v = z[column + local];
                z_rr[(ii, jj)] = v;
                z_rr[(jj, ii)] = v;
            }
        }
        // Z_rs = −Z_rr U
        let mut z_rs = Mat::<f64>::zeros(r, c);
        matmul(z_rs.as_mut(), Accum::Replace, z_rr.as_ref(), ut.transpose(), -1.0, Par::Seq);
        // Z_ss = L_ss⁻ᵀ L_ss⁻¹ − Uᵀ Z_rs
        let mut w = Mat::<f64>::identity(c, c);
        solve_lower_triangular_in_place(l_ss.as_ref(), w.as_mut(), Par::Seq);
        let mut z_ss = Mat::<f64>::zeros(c, c);
        matmul(z_ss.as_mut(), Accum::Replace, w.transpose(), w.as_ref(), 1.0, Par::Seq);
        matmul(z_ss.as_mut(), Accum::Add, ut.as_ref(), z_rs.as_ref(), -1.0, Par::Seq);
        for j in 0..c {
            for i in j..c {
                z[p.offset + j * h + i] = z_ss[(i, j)];
            }
            for i in 0..r {
                z[p.offset + j * h + c + i] = z_rs[(i, j)];
            }
        }
    }
    Some(z)
}

/// One triangle of a pattern: column pointers and row indices (sorted within each column).
type Triangle = (Vec<usize>, Vec<usize>);

/// A symmetric pattern given by its lower triangle `(col_ptr, row_idx)`, with variable `v`
/// renumbered `rank[v]`: the lower and the upper triangle of the result, and per entry of the
/// input its place in the lower one. Three counting passes, no sort: entries bucketed by their
/// larger index, read back in that order into columns by the smaller (so rows arrive sorted),
/// and that read back into the upper triangle the same way.
fn permuted_triangles(col_ptr: &[usize], row_idx: &[usize], rank: &[usize]) -> (Triangle, Triangle, Vec<usize>) {
    let n = rank.len();
    let nnz = row_idx.len();
    // column pointers from per-column counts
    let pointers = |count: &dyn Fn(&mut Vec<usize>)| {
        let mut ptr = vec![0usize; n + 1];
        count(&mut ptr);
        for c in 0..n {
            ptr[c + 1] += ptr[c];
        }
        ptr
    };
    let ends = |k: usize, c: usize| {
        let (a, b) = (rank[row_idx[k]], rank[c]);
        (a.min(b), a.max(b))
    };
    // pass 1: by the larger index (an upper triangle, rows unsorted), keeping each entry's input index
    let by_max = pointers(&|ptr| {
        for c in 0..n {
            for k in col_ptr[c]..col_ptr[c + 1] {
                ptr[ends(k, c).1 + 1] += 1;
            }
        }
    });
    let mut next = by_max.clone();
    let mut bucket = vec![(0usize, 0usize); nnz];
    for c in 0..n {
        for k in col_ptr[c]..col_ptr[c + 1] {
            let (lo, hi) = ends(k, c);
            bucket[next[hi]] = (lo, k);
            next[hi] += 1;
        }
    }
    // pass 2: into the lower triangle's columns (the smaller index), rows (the larger) ascending
    let lower_ptr = pointers(&|ptr| {
        for &(lo, _) in &bucket {
            ptr[lo + 1] += 1;
        }
    });
    let mut next = lower_ptr.clone();
    let (mut lower_rows, mut to_lower) = (vec![0usize; nnz], vec![0usize; nnz]);
    for hi in 0..n {
        for &(lo, k) in &bucket[by_max[hi]..by_max[hi + 1]] {
            lower_rows[next[lo]] = hi;
            to_lower[k] = next[lo];
            next[lo] += 1;
        }
    }
    // pass 3: the transpose, rows (the smaller index) ascending
    let mut next = by_max.clone();
    let mut upper_rows = vec![0usize; nnz];
    for lo in 0..n {
        for &hi in &lower_rows[lower_ptr[lo]..lower_ptr[lo + 1]] {
            upper_rows[next[hi]] = lo;
            next[hi] += 1;
        }
    }
    ((lower_ptr, lower_rows), (by_max, upper_rows), to_lower)
}

/// The union of two column-compressed patterns of the same order whose row indices are
/// sorted within each column: its column pointers and row indices (sorted), and where each
/// entry of `a` and of `b` sits in it.
pub struct MergedPattern {
    pub col_ptr: Vec<usize>,
    pub row_idx: Vec<usize>,
    pub of_a: Vec<usize>,
    pub of_b: Vec<usize>,
}

pub fn merge_patterns(n: usize, a: (&[usize], &[usize]), b: (&[usize], &[usize])) -> MergedPattern {
    let (mut col_ptr, mut row_idx) = (Vec::with_capacity(n + 1), Vec::with_capacity(a.1.len().max(b.1.len())));
    let (mut of_a, mut of_b) = (vec![0; a.1.len()], vec![0; b.1.len()]);
    col_ptr.push(0);
    for c in 0..n {
        let (mut i, ie) = (a.0[c], a.0[c + 1]);
        let (mut j, je) = (b.0[c], b.0[c + 1]);
        while i < ie || j < je {
            let ra = if i < ie { a.1[i] } else { usize::MAX };
            let rb = if j < je { b.1[j] } else { usize::MAX };
            let r = ra.min(rb);
            if ra == r {
                of_a[i] = row_idx.len();
                i += 1;
            }
            if rb == r {
                of_b[j] = row_idx.len();
                j += 1;
            }
            row_idx.push(r);
        }
        col_ptr.push(row_idx.len());
    }
    MergedPattern { col_ptr, row_idx, of_a, of_b }
}

/// The symbolic analysis of a sparsity pattern, reusable while the pattern stays the same.
pub struct SymbolicCache {
    pairs: Vec<(usize, usize)>,
    pattern: SymbolicSparseColMat<usize>,
    argsort: Argsort<usize>,
    symbolic: SymbolicLlt<usize>,
}

/// Sparse factorisations run on the calling thread: swarmloc's systems are mostly too small
/// for faer's global Rayon parallelism to pay (it cost ~20 % in scheduling on the campus preset),
/// and parallelism comes from solving independent starts and components instead.
pub fn use_sequential_factorisation() {
    faer::set_global_parallelism(faer::Par::Seq);
}

/// A factorised SPD matrix.
pub struct Cholesky {
    llt: Llt<usize, f64>,
    n: usize,
}

impl Cholesky {
    pub fn solve(&self, b: &[f64]) -> Vec<f64> {
        let mut rhs = Mat::<f64>::from_fn(self.n, 1, |i, _| b[i]);
        self.llt.solve_in_place(rhs.as_mut());
        (0..self.n).map(|i| rhs[(i, 0)]).collect()
    }
    /// Solves for several right-hand sides at once (column-major `n × k`).
    pub fn solve_many(&self, cols: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let k = cols.len();
        let mut rhs = Mat::<f64>::from_fn(self.n, k, |i, j| cols[j][i]);
        self.llt.solve_in_place(rhs.as_mut());
        (0..k).map(|j| (0..self.n).map(|i| rhs[(i, j)]).collect()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merged_patterns_hold_both_and_say_where() {
        // 3 columns; a: (0,0) (2,0) (1,1) (2,2); b: (0,0) (1,0) (1,1) (2,1)
        let a = (vec![0, 2, 3, 4], vec![0, 2, 1, 2]);
        let b = (vec![0, 2, 4, 4], vec![0, 1, 1, 2]);
        let m = merge_patterns(3, (&a.0, &a.1), (&b.0, &b.1));
        assert_eq!(m.col_ptr, [0, 3, 5, 6]);
        assert_eq!(m.row_idx, [0, 1, 2, 1, 2, 2]);
        assert_eq!(m.of_a, [0, 2, 3, 5]);
        assert_eq!(m.of_b, [0, 1, 3, 4]);
    }

    #[test]
    fn solves_small_spd_system() {
        // path Laplacian + identity
        let mut b = SymmetricBuilder::new(3);
        for i in 0..3 {
            b.add(i, i, 1.0);
        }
        for (i, j) in [(0, 1), (1, 2)] {
            b.add(i, i, 1.0);
            b.add(j, j, 1.0);
            b.add(j, i, -1.0);
        }
        let x_true = [1.0, -2.0, 0.5];
        // H = [[2,-1,0],[-1,3,-1],[0,-1,2]]
        let rhs = [2.0 * 1.0 + 2.0, -1.0 - 6.0 - 0.5, 2.0 + 1.0];
        let x = b.factor().unwrap().solve(&rhs);
        for i in 0..3 {
            assert!((x[i] - x_true[i]).abs() < 1e-12, "{x:?}");
        }
    }

    /// Lower triangle of a 2D grid Laplacian with a weak diagonal (condition number ~10⁴,
    /// like the damped normal equations), in pattern order.
    fn grid_system(side: usize) -> (usize, Vec<usize>, Vec<usize>, Vec<f64>) {
        let n = side * side;
        let (mut col_ptr, mut row_idx, mut values) = (vec![0], Vec::new(), Vec::new());
        for c in 0..n {
            let (i, j) = (c / side, c % side);
            let degree = [i > 0, i + 1 < side, j > 0, j + 1 < side].iter().filter(|&&b| b).count();
            row_idx.push(c);
            values.push(degree as f64 + 1e-3);
            if j + 1 < side {
                row_idx.push(c + 1);
                values.push(-1.0);
            }
            if i + 1 < side {
                row_idx.push(c + side);
                values.push(-1.0);
            }
            col_ptr.push(row_idx.len());
        }
        (n, col_ptr, row_idx, values)
    }

    /// Like [`grid_system`] on a `side³` cube (6 neighbours): more fill, a supernodal factor.
    fn cube_system(side: usize) -> (usize, Vec<usize>, Vec<usize>, Vec<f64>) {
        let n = side * side * side;
        let (mut col_ptr, mut row_idx, mut values) = (vec![0], Vec::new(), Vec::new());
        for c in 0..n {
            let (i, j, k) = (c / (side * side), (c / side) % side, c % side);
            let up = [(k + 1 < side, 1), (j + 1 < side, side), (i + 1 < side, side * side)];
            let degree = [i > 0, i + 1 < side, j > 0, j + 1 < side, k > 0, k + 1 < side].iter().filter(|&&b| b).count();
            row_idx.push(c);
            values.push(degree as f64 + 1e-3);
            for (inside, step) in up {
                if inside {
                    row_idx.push(c + step);
                    values.push(-1.0);
                }
            }
            col_ptr.push(row_idx.len());
        }
        (n, col_ptr, row_idx, values)
    }

    /// `(n, col_ptr, row_idx, values)` with each variable replaced by a dense `k × k` block
    /// (`v·(I + J/2)`, J all ones), so that the factor has supernodes.
    fn block_system(
        (n, col_ptr, row_idx, values): (usize, Vec<usize>, Vec<usize>, Vec<f64>),
        k: usize,
    ) -> (usize, Vec<usize>, Vec<usize>, Vec<f64>) {
        let (mut cp, mut ri, mut vals) = (vec![0], Vec::new(), Vec::new());
        for c in 0..n {
            for a in 0..k {
                for e in col_ptr[c]..col_ptr[c + 1] {
                    let r = row_idx[e];
                    for b in 0..k {
                        if r == c && b < a {
                            continue;
                        }
                        ri.push(r * k + b);
                        let m = if a == b { 1.0 } else { 0.0 } + 0.5;
                        vals.push(values[e] * m);
                    }
                }
                cp.push(ri.len());
            }
        }
        (n * k, cp, ri, vals)
    }

    #[test]
    fn fixed_pattern_solves_to_double_precision() {
        let (n, col_ptr, row_idx, values) = grid_system(30);
        let x_true: Vec<f64> = (0..n).map(|k| ((k * 7919) % 101) as f64 / 10.0 - 5.0).collect();
        let mut fixed = FixedPattern::new(n, col_ptr, row_idx).unwrap();
        fixed.factor(&values).unwrap();
        let b = fixed.multiply(&x_true);
        let x = fixed.solve_refined(&b);
        let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
        let err: Vec<f64> = x.iter().zip(&x_true).map(|(a, b)| a - b).collect();
        // single precision alone leaves ~10⁻³ here; the refinement must bring it near 10⁻⁶
        assert!(norm(&err) / norm(&x_true) < 1e-5, "relative error {}", norm(&err) / norm(&x_true));
        let single = fixed.solve(&b);
        let err: Vec<f64> = single.iter().zip(&x_true).map(|(a, b)| a - b).collect();
        assert!(norm(&err) / norm(&x_true) > 1e-6, "the test must be hard for single precision");
    }

    #[test]
    fn the_inverse_diagonal_is_the_dense_inverses() {
        // a simplicial factor, and a supernodal one (each grid node a dense 4×4 block)
        for (system, block) in [(grid_system(6), 1), (cube_system(8), 4)] {
            let side = system.0;
            let (n, col_ptr, row_idx, values) = block_system(system, block);
            let mut fixed = FixedPattern::new(n, col_ptr.clone(), row_idx.clone()).unwrap();
            assert!(fixed.inverse_diagonal().is_none(), "no factor yet");
            let mut indefinite = values.clone();
            indefinite[0] = -1.0;
            assert!(fixed.factor(&indefinite).is_err());
            assert!(fixed.inverse_diagonal().is_none(), "a failed factorisation leaves no inverse");
            fixed.factor(&values).unwrap();
            let supernodal =
                matches!(fixed.symbolic.raw(), faer::sparse::linalg::cholesky::SymbolicCholeskyRaw::Supernodal(_));
            assert_eq!(supernodal, block > 1, "a grid of {side} nodes, {block}×{block} blocks");
            let d = fixed.inverse_diagonal().unwrap();
            let mut dense = faer::Mat::<f64>::zeros(n, n);
            for c in 0..n {
                for k in col_ptr[c]..col_ptr[c + 1] {
                    dense[(row_idx[k], c)] = values[k];
                    dense[(c, row_idx[k])] = values[k];
                }
            }
            let inv = dense.partial_piv_lu().solve(faer::Mat::<f64>::identity(n, n));
            for i in 0..n {
                // the f32 factor of a matrix of condition ~10⁴
                assert!((d[i] - inv[(i, i)]).abs() < 1e-3 * inv[(i, i)], "{side}: {i}: {} vs {}", d[i], inv[(i, i)]);
            }
        }
    }

    #[test]
    fn fixed_pattern_reports_an_indefinite_matrix() {
        let mut fixed = FixedPattern::new(2, vec![0, 2, 3], vec![0, 1, 1]).unwrap();
        assert!(matches!(fixed.factor(&[1.0, 2.0, 1.0]), Err(SparseError::NotPositiveDefinite)));
        assert!(fixed.factor(&[1.0, 2.0]).is_err(), "a wrong number of values is an error");
    }

    #[test]
    fn singular_is_an_error_not_a_panic() {
        let mut b = SymmetricBuilder::new(2);
        b.add(0, 0, 1.0);
        b.add(1, 1, 1.0);
        b.add(1, 0, -1.0);
        assert!(b.factor().is_err());
    }
}
