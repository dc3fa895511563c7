//! Sparse symmetric positive-definite systems `H x = b`, assembled from triplets and solved by
//! faer's supernodal sparse Cholesky (AMD ordering). Only the lower triangle is stored.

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
pub struct FixedPattern {
    pattern: SymbolicSparseColMat<usize>,
    symbolic: faer::sparse::linalg::cholesky::SymbolicCholesky<usize>,
    factor: Vec<f64>,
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
        let pattern = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        let symbolic =
            factorize_symbolic_cholesky(pattern.as_ref(), Side::Lower, SymmetricOrdering::Amd, Default::default())
                .map_err(|e| assembly(format!("{e:?}")))?;
        let par = faer::Par::Seq;
        let work = faer::dyn_stack::MemBuffer::new(
            symbolic
                .factorize_numeric_llt_scratch::<f64>(par, Default::default())
                .or(symbolic.solve_in_place_scratch::<f64>(1, par)),
        );
        let factor = vec![0.0; symbolic.len_val()];
        Ok(Self { pattern, symbolic, factor, work, n })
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
    pub fn factor(&mut self, values: &[f64]) -> Result<(), SparseError> {
        use faer::linalg::cholesky::llt::factor::LltRegularization;
        if values.len() != self.len() {
            return Err(SparseError::Assembly(format!("{} values for {} entries", values.len(), self.len())));
        }
        let mat = faer::sparse::SparseColMatRef::new(self.pattern.as_ref(), values);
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
            .map(|_| ())
            .map_err(|_| SparseError::NotPositiveDefinite)
    }
    /// Solves with the last factor.
    pub fn solve(&mut self, b: &[f64]) -> Vec<f64> {
        let mut rhs = Mat::<f64>::from_fn(self.n, 1, |i, _| b[i]);
        faer::sparse::linalg::cholesky::LltRef::new(&self.symbolic, &self.factor).solve_in_place_with_conj(
            faer::Conj::No,
            rhs.as_mut(),
            faer::Par::Seq,
            faer::dyn_stack::MemStack::new(&mut self.work),
        );
        (0..self.n).map(|i| rhs[(i, 0)]).collect()
    }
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

    #[test]
    fn singular_is_an_error_not_a_panic() {
        let mut b = SymmetricBuilder::new(2);
        b.add(0, 0, 1.0);
        b.add(1, 1, 1.0);
        b.add(1, 0, -1.0);
        assert!(b.factor().is_err());
    }
}
