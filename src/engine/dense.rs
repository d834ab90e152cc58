//! Dense numerics of the engine, perturbation and AMI: the one LU with
//! partial pivoting, generic over [`Scalar`] ([`Lu`]), dense or banded after
//! a reordering ([`LuOrdering`]), and the one symmetric generalised
//! eigensolver by Cholesky reduction ([`symmetric_modes`],
//! [`symmetric_eigenvalues`]).
//!
//! LU:
//! Contract: [`Lu::factor`] factors a square row-major matrix A given in
//! full (n×n); it fails with the (original) column whose pivot is below
//! `1e-13 · max|A|` (value part; max over the entries the factorisation
//! reads). `solve` and `solve_transpose` then overwrite b with A⁻¹ b and
//! A⁻ᵀ b. For dual numbers the result is the exact derivative of the f64
//! solve. No allocation after construction. [`Lu::factor_with`] takes
//! another pivot test ([`PivotTol`]): another ratio to max|A|, or an
//! absolute threshold (the time integrators: 0, an exactly zero or
//! non-finite pivot).
//!
//! Two storage schemes behind the same contract:
//! - dense ([`Lu::new`]): P A = L U over the whole matrix, O(n³/3) flops;
//!   for n ≤ [`SMALL_MAX`] `factor`/`factor_with`/`solve` run a copy of the
//!   general loops for that n (constant bounds, one elimination step per
//!   column): the same operations in the same order, so the same bits;
//! - banded ([`Lu::with_ordering`]): the rows and columns are first reordered,
//!   A′ = A[r, c] (A′ᵢⱼ = A_{rᵢ cⱼ}), so that A′ᵢⱼ = 0 outside
//!   i − k_l ≤ j ≤ i + k_u; then L_{n−1}P_{n−1}⋯L₀P₀ A′ = U with row
//!   interchanges inside the band (LAPACK `gbtrf`): L has k_l sub-diagonals,
//!   U has k_l + k_u super-diagonals, O(n k_l (k_l + k_u)) flops, and a solve
//!   O(n (2k_l + k_u)). Entries of A outside the declared pattern are not
//!   read (the caller guarantees they are zero). A x = b is solved as
//!   A′ y = b[r], x[c] = y; Aᵀ x = b as A′ᵀ z = b[c], x[r] = z (the
//!   permutations applied in place along their cycles).

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::fmt;

use super::scalar::Scalar;

/// A permutation p of 0..n applied in place: `gather` b ← b[p] (bᵢ ← b_{pᵢ}),
/// `scatter` b[p] ← b; cycles precomputed, no allocation when applied.
#[derive(Clone, Debug, PartialEq)]
struct Perm {
    p: Vec<usize>,
    inv: Vec<usize>,
    /// One index of every cycle longer than 1.
    starts: Vec<usize>,
}

impl Perm {
    fn new(p: Vec<usize>) -> Self {
        let n = p.len();
        let mut inv = vec![0; n];
        for (i, &j) in p.iter().enumerate() {
            inv[j] = i;
        }
        let mut seen = vec![false; n];
        let mut starts = Vec::new();
        for s in 0..n {
            if seen[s] || p[s] == s {
                seen[s] = true;
                continue;
            }
            starts.push(s);
            let mut i = s;
            while !seen[i] {
                seen[i] = true;
                i = p[i];
            }
        }
        Perm { p, inv, starts }
    }

    /// bᵢ ← b_{p(i)} along each cycle of `p`.
    fn apply<T: Copy>(p: &[usize], starts: &[usize], b: &mut [T]) {
        for &s in starts {
            let tmp = b[s];
            let mut i = s;
            loop {
                let j = p[i];
                if j == s {
                    b[i] = tmp;
                    break;
                }
                b[i] = b[j];
                i = j;
            }
        }
    }

    fn gather<T: Copy>(&self, b: &mut [T]) {
        Self::apply(&self.p, &self.starts, b);
    }

    /// [`Perm::apply`] on the rows of the row-major n×k `b` (by row swaps
    /// along each cycle: the same moves).
    fn apply_rows<T: Copy>(p: &[usize], starts: &[usize], b: &mut [T], k: usize) {
        for &s in starts {
            let mut i = s;
            loop {
                let j = p[i];
                if j == s {
                    break;
                }
                swap_rows(b, k, i, j);
                i = j;
            }
        }
    }

    fn gather_rows<T: Copy>(&self, b: &mut [T], k: usize) {
        Self::apply_rows(&self.p, &self.starts, b, k);
    }

    fn scatter_rows<T: Copy>(&self, b: &mut [T], k: usize) {
        Self::apply_rows(&self.inv, &self.starts, b, k);
    }

    /// b_{p(i)} ← bᵢ (the gather of the inverse; the cycles are shared).
    fn scatter<T: Copy>(&self, b: &mut [T]) {
        Self::apply(&self.inv, &self.starts, b);
    }
}

/// Swap rows i and j of the row-major matrix `b` with k columns.
fn swap_rows<T>(b: &mut [T], k: usize, i: usize, j: usize) {
    if i != j {
        let (lo, hi) = (i.min(j), i.max(j));
        let (head, tail) = b.split_at_mut(hi * k);
        head[lo * k..(lo + 1) * k].swap_with_slice(&mut tail[..k]);
    }
}

/// x ← x − f y over two rows.
#[inline]
fn axpy_row<T: Scalar>(x: &mut [T], f: T, y: &[T]) {
    for (x, &y) in x.iter_mut().zip(y) {
        *x -= f * y;
    }
}

/// x ← x / d over a row.
#[inline]
fn div_row<T: Scalar>(x: &mut [T], d: T) {
    for x in x.iter_mut() {
        *x = *x / d;
    }
}

/// Smallest order factored banded by [`LuOrdering::from_blocks`]: below it
/// the dense LU's contiguous substitutions are as fast as the band's
/// (`bench_banded`: at n = 15–30 the linearisation set-up ran 5 % slower
/// banded; from n ≈ 50 on both the nonlinear step and the set-up gain).
pub const MIN_BANDED: usize = 40;

/// The (rows, columns) of each block of a block-assembled matrix.
pub type Blocks = [(Vec<usize>, Vec<usize>)];

/// The reordering and bandwidths of a banded [`Lu`].
///
/// Contract: `rows`, `cols` are permutations of 0..n and, for every nonzero
/// A_{ij} of the pattern, the positions i′ of i in `rows` and j′ of j in
/// `cols` satisfy i′ − k_l ≤ j′ ≤ i′ + k_u.
#[derive(Clone, Debug, PartialEq)]
pub struct LuOrdering {
    n: usize,
    kl: usize,
    ku: usize,
    rows: Perm,
    cols: Perm,
}

impl LuOrdering {
    /// The ordering of a matrix assembled from blocks: `blocks` lists, for
    /// each block (an element), its rows and its columns; every entry of A
    /// outside the union of the blocks' row × column products is zero.
    ///
    /// Method: the blocks are ordered by reverse Cuthill–McKee on the graph
    /// of blocks that share a column (from a pseudo-peripheral block of least
    /// degree), or by its reverse (Cuthill–McKee); rows and columns take the
    /// position of the first block that holds them. Of these two and the
    /// natural order (identity) the one of least band cost n k_l (k_l + k_u)
    /// is kept (the first on a tie). Returns None below [`MIN_BANDED`]
    /// rows or when the band would cost more than the dense factorisation
    /// (n³/3).
    pub fn from_blocks(n: usize, blocks: &Blocks) -> Option<LuOrdering> {
        if n < MIN_BANDED {
            return None;
        }
        let rcm = Self::rcm(n, blocks);
        let cm: Vec<usize> = rcm.iter().rev().copied().collect();
        let best = [
            Self::with_order(n, blocks, &[], true),
            Self::with_order(n, blocks, &rcm, false),
            Self::with_order(n, blocks, &cm, false),
        ]
        .into_iter()
        .flatten()
        .min_by(|a, b| a.cost().total_cmp(&b.cost()))?;
        let dense = (n * n * n) as f64 / 3.0;
        (best.cost() < dense).then_some(best)
    }

    /// n k_l (k_l + k_u): the multiply-adds of the banded factorisation.
    fn cost(&self) -> f64 {
        (self.n * self.kl.max(1) * (self.kl + self.ku + 1)) as f64
    }

    /// Lower and upper bandwidths k_l, k_u.
    pub fn bandwidths(&self) -> (usize, usize) {
        (self.kl, self.ku)
    }

    /// Reverse Cuthill–McKee order of the blocks (graph: blocks sharing a
    /// column), component by component.
    fn rcm(n: usize, blocks: &Blocks) -> Vec<usize> {
        let nb = blocks.len();
        let mut of_col: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (b, (_, cols)) in blocks.iter().enumerate() {
            for &c in cols {
                of_col[c].push(b);
            }
        }
        let mut adj: Vec<Vec<usize>> = vec![Vec::new(); nb];
        for (b, (_, cols)) in blocks.iter().enumerate() {
            for &c in cols {
                adj[b].extend(of_col[c].iter().copied().filter(|&o| o != b));
            }
            adj[b].sort_unstable();
            adj[b].dedup();
        }
        let bfs = |start: usize, visited: &mut [bool], out: &mut Vec<usize>| {
            let first = out.len();
            visited[start] = true;
            out.push(start);
            let mut head = first;
            while head < out.len() {
                let b = out[head];
                head += 1;
                let mut next: Vec<usize> =
                    adj[b].iter().copied().filter(|&o| !visited[o]).collect();
                next.sort_by_key(|&o| adj[o].len());
                for o in next {
                    visited[o] = true;
                    out.push(o);
                }
            }
        };
        let mut order = Vec::with_capacity(nb);
        let mut visited = vec![false; nb];
        for s in 0..nb {
            if visited[s] {
                continue;
            }
            // pseudo-peripheral start: the last block of a BFS from the
            // least-degree block of this component, twice
            let mut comp = Vec::new();
            let mut tmp = visited.clone();
            bfs(s, &mut tmp, &mut comp);
            let mut start = *comp.iter().min_by_key(|&&b| adj[b].len()).unwrap_or(&s);
            for _ in 0..2 {
                let mut tmp = visited.clone();
                let mut o = Vec::new();
                bfs(start, &mut tmp, &mut o);
                start = *o.last().unwrap_or(&start);
            }
            let mut o = Vec::new();
            bfs(start, &mut visited, &mut o);
            o.reverse();
            order.extend(o);
        }
        order
    }

    /// The ordering that places rows/columns by the first block of `order`
    /// holding them (`identity`: rows and columns in natural order), with its
    /// bandwidths; None if some row or column is in no block.
    fn with_order(
        n: usize,
        blocks: &Blocks,
        order: &[usize],
        identity: bool,
    ) -> Option<LuOrdering> {
        let (rows, cols) = if identity {
            ((0..n).collect::<Vec<_>>(), (0..n).collect::<Vec<_>>())
        } else {
            let mut rows = Vec::with_capacity(n);
            let mut cols = Vec::with_capacity(n);
            let (mut rs, mut cs) = (vec![false; n], vec![false; n]);
            for &b in order {
                let (r, c) = &blocks[b];
                for &i in r {
                    if !rs[i] {
                        rs[i] = true;
                        rows.push(i);
                    }
                }
                for &j in c {
                    if !cs[j] {
                        cs[j] = true;
                        cols.push(j);
                    }
                }
            }
            if rows.len() != n || cols.len() != n {
                return None;
            }
            (rows, cols)
        };
        let (mut rpos, mut cpos) = (vec![0; n], vec![0; n]);
        for (k, &i) in rows.iter().enumerate() {
            rpos[i] = k;
        }
        for (k, &j) in cols.iter().enumerate() {
            cpos[j] = k;
        }
        let (mut kl, mut ku) = (0usize, 0usize);
        for (r, c) in blocks {
            for &i in r {
                for &j in c {
                    let (a, b) = (rpos[i], cpos[j]);
                    if a > b {
                        kl = kl.max(a - b);
                    } else {
                        ku = ku.max(b - a);
                    }
                }
            }
        }
        Some(LuOrdering {
            n,
            kl,
            ku,
            rows: Perm::new(rows),
            cols: Perm::new(cols),
        })
    }
}

/// Storage of the factors: dense (row-major and transposed) or banded.
#[derive(Clone, Debug)]
enum Factors<T> {
    Dense {
        /// L\U packed, row-major (unit diagonal of L implied).
        a: Vec<T>,
        /// The same factors transposed (columns contiguous), for the
        /// column-oriented (axpy, vectorisable) forward and back
        /// substitution.
        at: Vec<T>,
    },
    Banded {
        ord: LuOrdering,
        /// Row i of A′ then U: column j at `ab[i·w + j + k_l − i]`,
        /// w = 2k_l + k_u + 1.
        ab: Vec<T>,
        /// Multipliers of elimination step k: `l[k·k_l + (i − k − 1)]`.
        l: Vec<T>,
    },
}

/// The pivot test of a factorisation: the pivot p of a column fails when
/// |p| (value part) is at most the threshold or is NaN.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PivotTol {
    /// Threshold `ratio` · max|A| ([`Lu::factor`]: 1e-13).
    Relative(f64),
    /// The threshold itself; an infinite pivot fails too.
    Absolute(f64),
}

/// The pivot threshold of [`Lu::factor`] relative to max|A|.
const DEFAULT_RATIO: f64 = 1e-13;

/// The largest n of a dense [`Lu`] with its own copy of the loops (constant
/// bounds; the same bits as the general loops).
pub const SMALL_MAX: usize = 16;

#[derive(Clone, Debug)]
pub struct Lu<T> {
    n: usize,
    f: Factors<T>,
    piv: Vec<usize>,
}

impl<T: Scalar> Lu<T> {
    /// Dense factorisation of an n×n matrix.
    pub fn new(n: usize) -> Self {
        Lu {
            n,
            f: Factors::Dense {
                a: vec![T::zero(); n * n],
                at: vec![T::zero(); n * n],
            },
            piv: vec![0; n],
        }
    }

    /// Banded factorisation in the order `ord` (see [`LuOrdering`]).
    pub fn with_ordering(ord: &LuOrdering) -> Self {
        let n = ord.n;
        let w = 2 * ord.kl + ord.ku + 1;
        Lu {
            n,
            f: Factors::Banded {
                ab: vec![T::zero(); n * w],
                l: vec![T::zero(); n * ord.kl],
                ord: ord.clone(),
            },
            piv: vec![0; n],
        }
    }

    /// Banded if `ord` is given, else dense.
    pub fn structured(n: usize, ord: Option<&LuOrdering>) -> Self {
        match ord {
            Some(o) if o.n == n => Self::with_ordering(o),
            _ => Self::new(n),
        }
    }

    pub fn n(&self) -> usize {
        self.n
    }

    /// True for the banded storage.
    pub fn is_banded(&self) -> bool {
        matches!(self.f, Factors::Banded { .. })
    }

    /// Factor `a` (n×n row-major). Err(column) if numerically singular.
    pub fn factor(&mut self, a: &[T]) -> Result<(), usize> {
        self.factor_with(a, PivotTol::Relative(DEFAULT_RATIO))
    }

    /// [`Lu::factor`] with the pivot test `tol`.
    pub fn factor_with(&mut self, a: &[T], tol: PivotTol) -> Result<(), usize> {
        match &mut self.f {
            Factors::Dense { a: fa, at } => {
                Self::factor_dense(self.n, a, fa, at, &mut self.piv, tol)
            }
            Factors::Banded { ord, ab, l } => {
                Self::factor_banded(a, ord, ab, l, &mut self.piv, tol)
            }
        }
    }

    fn factor_dense(
        n: usize,
        src: &[T],
        a: &mut [T],
        at: &mut [T],
        piv: &mut [usize],
        tol: PivotTol,
    ) -> Result<(), usize> {
        a.copy_from_slice(&src[..n * n]);
        let tiny = match tol {
            PivotTol::Relative(ratio) => {
                let amax = a.iter().fold(0.0f64, |m, v| m.max(v.re().abs()));
                ratio * amax.max(f64::MIN_POSITIVE)
            }
            PivotTol::Absolute(t) => t,
        };
        let absolute = matches!(tol, PivotTol::Absolute(_));
        // the copy of the loops for a small n (`at` is not used by its solve)
        macro_rules! small {
            ($($m:literal)*) => {
                match n {
                    $($m => {
                        let (rows, _) = a.as_chunks_mut::<$m>();
                        if let Ok(rows) = <&mut [[T; $m]; $m]>::try_from(rows) {
                            return Self::factor_small::<$m>(rows, piv, tiny, absolute);
                        }
                    })*
                    _ => {}
                }
            };
        }
        small!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16);
        Self::factor_general(n, a, at, piv, tiny, absolute)
    }

    /// The general dense loops of [`Lu::factor_with`] on `a` (a copy of A):
    /// a pivot fails when |p| ≤ `tiny`, is NaN or (`absolute`) infinite.
    fn factor_general(
        n: usize,
        a: &mut [T],
        at: &mut [T],
        piv: &mut [usize],
        tiny: f64,
        absolute: bool,
    ) -> Result<(), usize> {
        for k in 0..n {
            let mut p = k;
            let mut best = a[k * n + k].re().abs();
            for i in k + 1..n {
                let v = a[i * n + k].re().abs();
                if v > best {
                    best = v;
                    p = i;
                }
            }
            // NaN-safe: a NaN pivot is singular too
            if best.is_nan() || best <= tiny || (absolute && best.is_infinite()) {
                return Err(k);
            }
            piv[k] = p;
            if p != k {
                for j in 0..n {
                    a.swap(k * n + j, p * n + j);
                }
            }
            let d = a[k * n + k];
            // rows below k against row k (disjoint slices: no bounds checks)
            let (top, bottom) = a[..n * n].split_at_mut((k + 1) * n);
            let row_k = &top[k * n + k + 1..(k + 1) * n];
            for row_i in bottom.chunks_exact_mut(n) {
                let f = row_i[k] / d;
                row_i[k] = f;
                if f.re() != 0.0 || f != T::zero() {
                    for (x, &u) in row_i[k + 1..].iter_mut().zip(row_k) {
                        *x -= f * u;
                    }
                }
            }
        }
        for i in 0..n {
            for j in 0..n {
                at[j * n + i] = a[i * n + j];
            }
        }
        Ok(())
    }

    /// [`Lu::factor_general`] for n = N (no `at`): one [`Lu::eliminate`]
    /// per column, each with constant loop bounds.
    fn factor_small<const N: usize>(
        a: &mut [[T; N]; N],
        piv: &mut [usize],
        tiny: f64,
        absolute: bool,
    ) -> Result<(), usize> {
        macro_rules! steps {
            ($($k:literal)*) => { $(Self::eliminate::<N, $k>(a, piv, tiny, absolute)?;)* };
        }
        steps!(0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15);
        Ok(())
    }

    /// Step K of [`Lu::factor_general`] on an N×N matrix (nothing for
    /// K ≥ N): the pivot of column K, the row swap, the multipliers and the
    /// update of the rows below, in the general loops' order.
    #[inline(always)]
    fn eliminate<const N: usize, const K: usize>(
        a: &mut [[T; N]; N],
        piv: &mut [usize],
        tiny: f64,
        absolute: bool,
    ) -> Result<(), usize> {
        if K >= N {
            return Ok(());
        }
        let mut p = K;
        let mut best = a[K][K].re().abs();
        for i in K + 1..N {
            let v = a[i][K].re().abs();
            if v > best {
                best = v;
                p = i;
            }
        }
        if best.is_nan() || best <= tiny || (absolute && best.is_infinite()) {
            return Err(K);
        }
        piv[K] = p;
        if p != K {
            a.swap(K, p);
        }
        let d = a[K][K];
        let row_k = a[K];
        for row_i in a[K + 1..].iter_mut() {
            let f = row_i[K] / d;
            row_i[K] = f;
            if f.re() != 0.0 || f != T::zero() {
                for j in K + 1..N {
                    row_i[j] -= f * row_k[j];
                }
            }
        }
        Ok(())
    }

    /// The solve of [`Lu::factor_small`]'s factors: [`Lu::solve_general`]
    /// with L and U read from the row-major `a` (the same products in the
    /// same order).
    fn solve_small<const N: usize>(a: &[[T; N]; N], piv: &[usize], b: &mut [T; N]) {
        for k in 0..N {
            b.swap(k, piv[k]);
        }
        for j in 0..N {
            let bj = b[j];
            for i in j + 1..N {
                b[i] -= a[i][j] * bj;
            }
        }
        for j in (0..N).rev() {
            let bj = b[j] / a[j][j];
            b[j] = bj;
            for i in 0..j {
                b[i] -= a[i][j] * bj;
            }
        }
    }

    fn factor_banded(
        src: &[T],
        ord: &LuOrdering,
        ab: &mut [T],
        l: &mut [T],
        piv: &mut [usize],
        tol: PivotTol,
    ) -> Result<(), usize> {
        let (n, kl, ku) = (ord.n, ord.kl, ord.ku);
        let w = 2 * kl + ku + 1;
        let (rows, cols) = (&ord.rows.p, &ord.cols.p);
        for i in 0..n {
            let row = &mut ab[i * w..(i + 1) * w];
            row.fill(T::zero());
            let s = &src[rows[i] * n..(rows[i] + 1) * n];
            for j in i.saturating_sub(kl)..(i + ku + 1).min(n) {
                row[j + kl - i] = s[cols[j]];
            }
        }
        let tiny = match tol {
            PivotTol::Relative(ratio) => {
                // max |A| over the band (zeros included), four independent chains
                let mut m4 = [0.0f64; 4];
                let mut chunks = ab.chunks_exact(4);
                for c in &mut chunks {
                    for (m, v) in m4.iter_mut().zip(c) {
                        *m = m.max(v.re().abs());
                    }
                }
                let amax = chunks
                    .remainder()
                    .iter()
                    .fold(m4[0].max(m4[1]).max(m4[2].max(m4[3])), |m, v| {
                        m.max(v.re().abs())
                    });
                ratio * amax.max(f64::MIN_POSITIVE)
            }
            PivotTol::Absolute(t) => t,
        };
        let absolute = matches!(tol, PivotTol::Absolute(_));
        for k in 0..n {
            let last = (k + kl).min(n - 1);
            let ju = (k + kl + ku).min(n - 1);
            let mut p = k;
            let mut best = ab[k * w + kl].re().abs();
            for i in k + 1..=last {
                let v = ab[i * w + k + kl - i].re().abs();
                if v > best {
                    best = v;
                    p = i;
                }
            }
            if best.is_nan() || best <= tiny || (absolute && best.is_infinite()) {
                return Err(cols[k]);
            }
            piv[k] = p;
            if p != k {
                for j in k..=ju {
                    ab.swap(k * w + j + kl - k, p * w + j + kl - p);
                }
            }
            let (head, tail) = ab.split_at_mut((k + 1) * w);
            let urow = &head[k * w + kl..k * w + kl + ju - k + 1];
            let d = urow[0];
            for i in k + 1..=last {
                let off = (i - k - 1) * w;
                let ri = &mut tail[off + k + kl - i..off + kl + ju - i + 1];
                let f = ri[0] / d;
                l[k * kl + (i - k - 1)] = f;
                if f.re() != 0.0 || f != T::zero() {
                    for (x, &u) in ri[1..].iter_mut().zip(&urow[1..]) {
                        *x -= f * u;
                    }
                }
            }
        }
        Ok(())
    }

    /// b ← A⁻¹ b.
    pub fn solve(&self, b: &mut [T]) {
        let n = self.n;
        match &self.f {
            Factors::Dense { a, at } => {
                macro_rules! small {
                    ($($m:literal)*) => {
                        match n {
                            $($m => {
                                let (rows, _) = a.as_chunks::<$m>();
                                if let (Ok(rows), Some(b)) =
                                    (<&[[T; $m]; $m]>::try_from(rows), b.get_mut(..$m))
                                {
                                    if let Ok(b) = <&mut [T; $m]>::try_from(b) {
                                        return Self::solve_small::<$m>(rows, &self.piv, b);
                                    }
                                }
                            })*
                            _ => {}
                        }
                    };
                }
                small!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16);
                Self::solve_general(n, at, &self.piv, b);
            }
            Factors::Banded { ord, ab, l } => {
                let (kl, ku) = (ord.kl, ord.ku);
                let w = 2 * kl + ku + 1;
                let b = &mut b[..n];
                ord.rows.gather(b);
                for k in 0..n {
                    b.swap(k, self.piv[k]);
                    let last = (k + kl).min(n - 1);
                    let (head, tail) = b.split_at_mut(k + 1);
                    let bk = head[k];
                    for (bi, &f) in tail[..last - k].iter_mut().zip(&l[k * kl..]) {
                        *bi -= f * bk;
                    }
                }
                for k in (0..n).rev() {
                    let ju = (k + kl + ku).min(n - 1);
                    let urow = &ab[k * w + kl..k * w + kl + ju - k + 1];
                    let mut s = b[k];
                    for (&u, &x) in urow[1..].iter().zip(&b[k + 1..=ju]) {
                        s -= u * x;
                    }
                    b[k] = s / urow[0];
                }
                ord.cols.scatter(b);
            }
        }
    }

    /// The general dense forward and back substitution of [`Lu::solve`]
    /// from the transposed factors `at`.
    fn solve_general(n: usize, at: &[T], piv: &[usize], b: &mut [T]) {
        for k in 0..n {
            b.swap(k, piv[k]);
        }
        // L y = b: column j of L is row j of Lᵀ
        for j in 0..n {
            let (head, tail) = b[..n].split_at_mut(j + 1);
            let bj = head[j];
            for (bi, &l) in tail.iter_mut().zip(&at[j * n + j + 1..(j + 1) * n]) {
                *bi -= l * bj;
            }
        }
        // U x = y: column j of U above the diagonal is row j of Uᵀ
        for j in (0..n).rev() {
            let (head, tail) = b[..n].split_at_mut(j);
            let bj = tail[0] / at[j * n + j];
            tail[0] = bj;
            for (bi, &u) in head.iter_mut().zip(&at[j * n..j * n + j]) {
                *bi -= u * bj;
            }
        }
    }

    /// b ← A⁻ᵀ b.
    pub fn solve_transpose(&self, b: &mut [T]) {
        let n = self.n;
        match &self.f {
            Factors::Dense { a, .. } => {
                // Uᵀ y = b: row i of U updates the later entries
                for i in 0..n {
                    let (head, tail) = b[..n].split_at_mut(i + 1);
                    let bi = head[i] / a[i * n + i];
                    head[i] = bi;
                    for (bj, &u) in tail.iter_mut().zip(&a[i * n + i + 1..(i + 1) * n]) {
                        *bj -= u * bi;
                    }
                }
                // Lᵀ z = y: row i of L updates the earlier entries
                for i in (0..n).rev() {
                    let (head, tail) = b[..n].split_at_mut(i);
                    let bi = tail[0];
                    for (bj, &l) in head.iter_mut().zip(&a[i * n..i * n + i]) {
                        *bj -= l * bi;
                    }
                }
                for k in (0..n).rev() {
                    b.swap(k, self.piv[k]);
                }
            }
            Factors::Banded { ord, ab, l } => {
                let (kl, ku) = (ord.kl, ord.ku);
                let w = 2 * kl + ku + 1;
                let b = &mut b[..n];
                ord.cols.gather(b);
                // Uᵀ y = b
                for k in 0..n {
                    let ju = (k + kl + ku).min(n - 1);
                    let urow = &ab[k * w + kl..k * w + kl + ju - k + 1];
                    let (head, tail) = b.split_at_mut(k + 1);
                    let bk = head[k] / urow[0];
                    head[k] = bk;
                    for (x, &u) in tail[..ju - k].iter_mut().zip(&urow[1..]) {
                        *x -= u * bk;
                    }
                }
                // (L_k P_k)ᵀ from the last step back
                for k in (0..n).rev() {
                    let last = (k + kl).min(n - 1);
                    let mut s = b[k];
                    for (&f, &x) in l[k * kl..k * kl + last - k].iter().zip(&b[k + 1..=last]) {
                        s -= f * x;
                    }
                    b[k] = s;
                    b.swap(k, self.piv[k]);
                }
                ord.rows.scatter(b);
            }
        }
    }
}

impl<T: Scalar> Lu<T> {
    /// B ← A⁻¹ B for the row-major n×k `b` (`b[i·k + c]`: column c is one
    /// right-hand side; k ≥ 1). One pass over the factors for all k
    /// columns, each row operation a contiguous loop over the columns; every
    /// column undergoes the operations of [`Lu::solve`] in the same order,
    /// so column c is [`Lu::solve`] of column c bit for bit.
    pub fn solve_many(&self, b: &mut [T], k: usize) {
        let n = self.n;
        let b = &mut b[..n * k];
        match &self.f {
            Factors::Dense { a, .. } => {
                // (the row-major factors: `at` is not kept for n ≤ SMALL_MAX)
                for r in 0..n {
                    swap_rows(b, k, r, self.piv[r]);
                }
                // L y = b
                for j in 0..n {
                    let (head, tail) = b.split_at_mut((j + 1) * k);
                    let bj = &head[j * k..];
                    for (ii, row) in tail.chunks_exact_mut(k).enumerate() {
                        axpy_row(row, a[(j + 1 + ii) * n + j], bj);
                    }
                }
                // U x = y
                for j in (0..n).rev() {
                    let (head, tail) = b.split_at_mut(j * k);
                    let bj = &mut tail[..k];
                    div_row(bj, a[j * n + j]);
                    for (i, row) in head.chunks_exact_mut(k).enumerate() {
                        axpy_row(row, a[i * n + j], bj);
                    }
                }
            }
            Factors::Banded { ord, ab, l } => {
                let (kl, ku) = (ord.kl, ord.ku);
                let w = 2 * kl + ku + 1;
                ord.rows.gather_rows(b, k);
                for r in 0..n {
                    swap_rows(b, k, r, self.piv[r]);
                    let last = (r + kl).min(n - 1);
                    let (head, tail) = b.split_at_mut((r + 1) * k);
                    let br = &head[r * k..];
                    for (ii, &f) in l[r * kl..r * kl + last - r].iter().enumerate() {
                        axpy_row(&mut tail[ii * k..(ii + 1) * k], f, br);
                    }
                }
                for r in (0..n).rev() {
                    let ju = (r + kl + ku).min(n - 1);
                    let urow = &ab[r * w + kl..r * w + kl + ju - r + 1];
                    let (head, tail) = b.split_at_mut((r + 1) * k);
                    let br = &mut head[r * k..];
                    for (jj, &u) in urow[1..].iter().enumerate() {
                        axpy_row(br, u, &tail[jj * k..(jj + 1) * k]);
                    }
                    div_row(br, urow[0]);
                }
                ord.cols.scatter_rows(b, k);
            }
        }
    }

    /// B ← A⁻ᵀ B for the row-major n×k `b`, as [`Lu::solve_many`]: column c
    /// is [`Lu::solve_transpose`] of column c bit for bit.
    pub fn solve_transpose_many(&self, b: &mut [T], k: usize) {
        let n = self.n;
        let b = &mut b[..n * k];
        match &self.f {
            Factors::Dense { a, .. } => {
                // Uᵀ y = b: row i of U updates the later entries
                for i in 0..n {
                    let (head, tail) = b.split_at_mut((i + 1) * k);
                    let bi = &mut head[i * k..];
                    div_row(bi, a[i * n + i]);
                    for (jj, &u) in a[i * n + i + 1..(i + 1) * n].iter().enumerate() {
                        axpy_row(&mut tail[jj * k..(jj + 1) * k], u, bi);
                    }
                }
                // Lᵀ z = y: row i of L updates the earlier entries
                for i in (0..n).rev() {
                    let (head, tail) = b.split_at_mut(i * k);
                    let bi = &tail[..k];
                    for (j, &l) in a[i * n..i * n + i].iter().enumerate() {
                        axpy_row(&mut head[j * k..(j + 1) * k], l, bi);
                    }
                }
                for r in (0..n).rev() {
                    swap_rows(b, k, r, self.piv[r]);
                }
            }
            Factors::Banded { ord, ab, l } => {
                let (kl, ku) = (ord.kl, ord.ku);
                let w = 2 * kl + ku + 1;
                ord.cols.gather_rows(b, k);
                // Uᵀ y = b
                for r in 0..n {
                    let ju = (r + kl + ku).min(n - 1);
                    let urow = &ab[r * w + kl..r * w + kl + ju - r + 1];
                    let (head, tail) = b.split_at_mut((r + 1) * k);
                    let br = &mut head[r * k..];
                    div_row(br, urow[0]);
                    for (jj, &u) in urow[1..].iter().enumerate() {
                        axpy_row(&mut tail[jj * k..(jj + 1) * k], u, br);
                    }
                }
                // (L_r P_r)ᵀ from the last step back
                for r in (0..n).rev() {
                    let last = (r + kl).min(n - 1);
                    let (head, tail) = b.split_at_mut((r + 1) * k);
                    let br = &mut head[r * k..];
                    for (jj, &f) in l[r * kl..r * kl + last - r].iter().enumerate() {
                        axpy_row(br, f, &tail[jj * k..(jj + 1) * k]);
                    }
                    swap_rows(b, k, r, self.piv[r]);
                }
                ord.rows.scatter_rows(b, k);
            }
        }
    }
}

/// Why the generalised eigenproblem K φ = λ M φ cannot be reduced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EigenError {
    /// M is not positive definite.
    MassNotPositiveDefinite,
    /// A triangular solve with the Cholesky factor failed.
    SingularFactor,
    /// The symmetric QR iteration did not converge within 30 n steps, or
    /// left a non-finite eigenvalue (a non-finite K or M).
    NotConverged,
}

impl fmt::Display for EigenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            EigenError::MassNotPositiveDefinite => "mass matrix is not positive definite",
            EigenError::SingularFactor => "singular Cholesky factor",
            EigenError::NotConverged => {
                "the eigenvalue iteration did not converge (non-finite stiffness or mass)"
            }
        })
    }
}

impl std::error::Error for EigenError {}

/// Reusable buffers of the generalised symmetric eigensolver
/// ([`symmetric_modes_in`], [`symmetric_eigenvalues_in`]): they grow to the
/// largest n seen and are then reused, so that a loop over many problems of
/// one size allocates only the results. The results do not depend on what
/// the workspace went through before.
#[derive(Clone, Debug, Default)]
pub struct EigenWorkspace {
    /// The Cholesky factor L (lower triangle, row-major n×n).
    l: Vec<f64>,
    /// L⁻¹ K_s, then A = L⁻¹ K_s L⁻ᵀ, then the Householder vectors (row k:
    /// v_k in the columns k+1..n).
    a: Vec<f64>,
    /// Qᵀ, then the eigenvectors of A as rows.
    z: Vec<f64>,
    /// The tridiagonal T = Qᵀ A Q: diagonal, off-diagonal (e_i couples i
    /// and i+1), the reflections' β, and a scratch vector.
    d: Vec<f64>,
    e: Vec<f64>,
    beta: Vec<f64>,
    p: Vec<f64>,
    order: Vec<usize>,
    /// The component of each DOF and a stack ([`decoupled_components`]).
    root: Vec<usize>,
    stack: Vec<usize>,
}

impl EigenWorkspace {
    pub fn new() -> Self {
        Self::default()
    }

    fn size_for(&mut self, n: usize) {
        for v in [&mut self.l, &mut self.a, &mut self.z] {
            v.resize(n * n, 0.0);
        }
        for v in [&mut self.d, &mut self.e, &mut self.beta, &mut self.p] {
            v.resize(n, 0.0);
        }
    }

    /// The reduction of K φ = λ M φ from the symmetric parts ½(X + Xᵀ) of
    /// the row-major n×n `k`, `m`: M_s = L Lᵀ (Cholesky, row by row), then
    /// X = L⁻¹ K_s (forward substitution on whole rows) and the lower
    /// triangle of A = X L⁻ᵀ (row i solves A_i Lᵀ = X_i in place), mirrored
    /// into the upper one, so A is exactly symmetric.
    fn reduce(&mut self, k: &[f64], m: &[f64], n: usize) -> Result<(), EigenError> {
        self.size_for(n);
        let (l, a) = (&mut self.l[..n * n], &mut self.a[..n * n]);
        for i in 0..n {
            let (done, row) = l.split_at_mut(i * n);
            let row = &mut row[..n];
            for j in 0..i {
                let lj = &done[j * n..j * n + j + 1];
                row[j] = (0.5 * (m[i * n + j] + m[j * n + i]) - dot(&row[..j], &lj[..j])) / lj[j];
            }
            let s = m[i * n + i] - dot(&row[..i], &row[..i]);
            // also refuses NaN
            if s.is_nan() || s <= 0.0 {
                return Err(EigenError::MassNotPositiveDefinite);
            }
            row[i] = s.sqrt();
        }
        for i in 0..n {
            let (done, row) = a.split_at_mut(i * n);
            let row = &mut row[..n];
            for (j, x) in row.iter_mut().enumerate() {
                *x = 0.5 * (k[i * n + j] + k[j * n + i]);
            }
            for (p, &lip) in l[i * n..i * n + i].iter().enumerate() {
                for (x, &y) in row.iter_mut().zip(&done[p * n..(p + 1) * n]) {
                    *x -= lip * y;
                }
            }
            let lii = l[i * n + i];
            for x in row.iter_mut() {
                *x /= lii;
            }
        }
        for i in 0..n {
            let row = &mut a[i * n..i * n + i + 1];
            for c in 0..=i {
                let lc = &l[c * n..c * n + c + 1];
                row[c] = (row[c] - dot(&row[..c], &lc[..c])) / lc[c];
            }
        }
        for i in 0..n {
            for j in 0..i {
                a[j * n + i] = a[i * n + j];
            }
        }
        Ok(())
    }

    /// Householder tridiagonalisation of the symmetric A (Golub & Van Loan
    /// §8.3.1): for k = 0..n−2 the reflection H_k = I − β_k v_k v_kᵀ maps
    /// A[k+1.., k] to ∓‖·‖ e₁ and A[k+1.., k+1..] ← H_k A H_k (the rank-2
    /// update B − v wᵀ − w vᵀ, which keeps B exactly symmetric); v_k is
    /// kept in row k. Gives T = Qᵀ A Q, Q = H_0 ⋯ H_{n−3}.
    fn tridiagonalise(&mut self, n: usize) {
        let (a, d, e) = (&mut self.a[..n * n], &mut self.d[..n], &mut self.e[..n]);
        let (beta, p) = (&mut self.beta[..n], &mut self.p[..n]);
        for k in 0..n.saturating_sub(2) {
            let (head, tail) = a.split_at_mut((k + 1) * n);
            d[k] = head[k * n + k];
            let x = &mut head[k * n + k + 1..(k + 1) * n];
            let sigma = dot(&x[1..], &x[1..]);
            if sigma == 0.0 {
                e[k] = x[0];
                beta[k] = 0.0;
                continue;
            }
            let x0 = x[0];
            let alpha = (x0 * x0 + sigma).sqrt();
            let (v0, ek) = if x0 >= 0.0 {
                (x0 + alpha, -alpha)
            } else {
                (x0 - alpha, alpha)
            };
            e[k] = ek;
            x[0] = v0;
            let b = 1.0 / (alpha * (alpha + x0.abs()));
            beta[k] = b;
            let mm = n - k - 1;
            let p = &mut p[..mm];
            for (i, pi) in p.iter_mut().enumerate() {
                *pi = b * dot(&tail[i * n + k + 1..(i + 1) * n], x);
            }
            let g = 0.5 * b * dot(p, x);
            for (pi, &vi) in p.iter_mut().zip(x.iter()) {
                *pi -= g * vi;
            }
            for i in 0..mm {
                let (vi, wi) = (x[i], p[i]);
                let row = &mut tail[i * n + k + 1..(i + 1) * n];
                for ((bij, &vj), &wj) in row.iter_mut().zip(x.iter()).zip(p.iter()) {
                    *bij -= vi * wj + wi * vj;
                }
            }
        }
        if n >= 2 {
            d[n - 2] = a[(n - 2) * n + n - 2];
            e[n - 2] = a[(n - 2) * n + n - 1];
        }
        if n >= 1 {
            d[n - 1] = a[n * n - 1];
            e[n - 1] = 0.0;
        }
    }

    /// Z = Qᵀ = H_{n−3} ⋯ H_0, accumulated from the right starting with the
    /// last reflection (Z H_k changes only the rows and columns k+1..n).
    fn accumulate(&mut self, n: usize) {
        let (a, z, beta) = (&self.a[..n * n], &mut self.z[..n * n], &self.beta[..n]);
        z.fill(0.0);
        for i in 0..n {
            z[i * n + i] = 1.0;
        }
        for k in (0..n.saturating_sub(2)).rev() {
            let b = beta[k];
            if b == 0.0 {
                continue;
            }
            let v = &a[k * n + k + 1..(k + 1) * n];
            for r in k + 1..n {
                let row = &mut z[r * n + k + 1..(r + 1) * n];
                let s = b * dot(row, v);
                for (x, &vj) in row.iter_mut().zip(v) {
                    *x -= s * vj;
                }
            }
        }
    }

    /// The eigenvalues in `d` (and, with `vectors`, the eigenvectors of A as
    /// the rows of `z`) of the tridiagonal (d, e): implicit symmetric QR
    /// steps with the Wilkinson shift (Golub & Van Loan §8.3.3) on the
    /// lowest unreduced block, deflating e_i once |e_i| ≤ ε (|d_i| +
    /// |d_{i+1}|). The arithmetic on (d, e) does not depend on `vectors`, so
    /// the eigenvalues are the same bits either way. At most 30 n steps:
    /// returns false if they did not suffice (a non-finite entry never
    /// converges; the values are then left as they are).
    fn tridiagonal_qr(&mut self, n: usize, vectors: bool) -> bool {
        let (d, e, z) = (&mut self.d[..n], &mut self.e[..n], &mut self.z[..n * n]);
        if n < 2 {
            return true;
        }
        let mut hi = n - 1;
        let mut steps = 0;
        while hi > 0 {
            let mut lo = hi;
            while lo > 0 {
                let i = lo - 1;
                if e[i].abs() <= f64::EPSILON * (d[i].abs() + d[i + 1].abs()) {
                    e[i] = 0.0;
                    break;
                }
                lo -= 1;
            }
            if lo == hi {
                hi -= 1;
                continue;
            }
            if steps == 30 * n {
                return false;
            }
            steps += 1;
            let (tb, tc) = (e[hi - 1], d[hi]);
            let delta = 0.5 * (d[hi - 1] - tc);
            let mu = tc - tb * (tb / (delta + delta.hypot(tb).copysign(delta)));
            let mut x = d[lo] - mu;
            let mut y = e[lo];
            for k in lo..hi {
                let (c, s, r) = givens(x, y);
                if k > lo {
                    e[k - 1] = r;
                }
                let (ta, tb, tc) = (d[k], e[k], d[k + 1]);
                let (cc, ss, cs) = (c * c, s * s, c * s);
                let twocsb = 2.0 * cs * tb;
                d[k] = cc * ta + twocsb + ss * tc;
                d[k + 1] = ss * ta - twocsb + cc * tc;
                e[k] = cs * (tc - ta) + (cc - ss) * tb;
                if k + 1 < hi {
                    x = e[k];
                    y = s * e[k + 1];
                    e[k + 1] *= c;
                }
                if vectors {
                    let (upper, lower) = z.split_at_mut((k + 1) * n);
                    let (zk, zk1) = (&mut upper[k * n..], &mut lower[..n]);
                    for (p, q) in zk.iter_mut().zip(zk1.iter_mut()) {
                        let (u, w) = (*p, *q);
                        *p = c * u + s * w;
                        *q = c * w - s * u;
                    }
                }
            }
        }
        true
    }

    /// The eigenvalues of one coupled problem, ascending, into `lambda`
    /// (and with `phi`, the shapes Φ = L⁻ᵀ Y as its columns, row-major).
    /// A = L⁻¹ K L⁻ᵀ is scaled by the power of two nearest 1/max|A| before
    /// the tridiagonalisation and the eigenvalues scaled back: exact, so a
    /// problem of ordinary size keeps its bits, and one with entries near
    /// the ends of the f64 range (where vᵀv of a Householder vector would
    /// overflow or underflow) is solved at its own scale. Errors:
    /// [`EigenError::NotConverged`] for a non-finite A or an iteration that
    /// did not converge.
    fn connected(
        &mut self,
        k: &[f64],
        m: &[f64],
        n: usize,
        lambda: &mut [f64],
        phi: Option<&mut [f64]>,
    ) -> Result<(), EigenError> {
        self.reduce(k, m, n)?;
        let a = &mut self.a[..n * n];
        let amax = a.iter().fold(0.0f64, |x, v| x.max(v.abs()));
        if !amax.is_finite() || a.iter().any(|v| v.is_nan()) {
            return Err(EigenError::NotConverged);
        }
        // 2^−e with amax = f · 2^e, f in [0.5, 1): exact (e in range)
        let scale = if amax > 0.0 {
            let e = amax.log2().round() as i32;
            2f64.powi(-e.clamp(-1000, 1000))
        } else {
            1.0
        };
        if scale != 1.0 {
            a.iter_mut().for_each(|v| *v *= scale);
        }
        self.tridiagonalise(n);
        if phi.is_some() {
            self.accumulate(n);
        }
        let converged = self.tridiagonal_qr(n, phi.is_some());
        if scale != 1.0 {
            self.d[..n].iter_mut().for_each(|v| *v /= scale);
        }
        if !converged || self.d[..n].iter().any(|v| !v.is_finite()) {
            return Err(EigenError::NotConverged);
        }
        let d = &self.d[..n];
        self.order.clear();
        self.order.extend(0..n);
        self.order.sort_by(|&x, &y| d[x].total_cmp(&d[y]));
        for (l, &o) in lambda.iter_mut().zip(&self.order) {
            *l = d[o];
        }
        let Some(phi) = phi else {
            return Ok(());
        };
        let (z, l) = (&self.z[..n * n], &self.l[..n * n]);
        for (j, &o) in self.order.iter().enumerate() {
            for (i, &y) in z[o * n..(o + 1) * n].iter().enumerate() {
                phi[i * n + j] = y;
            }
        }
        // Lᵀ Φ = Y from the last row up
        for i in (0..n).rev() {
            let (row, done) = phi[i * n..].split_at_mut(n);
            for (p, phip) in done.chunks_exact(n).enumerate() {
                axpy(row, -l[(i + 1 + p) * n + i], phip);
            }
            let lii = l[i * n + i];
            if lii == 0.0 {
                return Err(EigenError::SingularFactor);
            }
            for x in row.iter_mut() {
                *x /= lii;
            }
        }
        Ok(())
    }
}

/// y += α x (over the shorter of the two).
pub(crate) fn axpy(y: &mut [f64], alpha: f64, x: &[f64]) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y += alpha * x;
    }
}

/// Σ a_i b_i over the shorter of the two, in ascending order (from the
/// start value of `f64::sum`).
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The plane rotation (c, s) with c x + s y = r ≥ 0, −s x + c y = 0
/// (r = hypot(x, y); c = 1, s = 0 if both are zero).
fn givens(x: f64, y: f64) -> (f64, f64, f64) {
    let mut r = (x * x + y * y).sqrt();
    if r.is_nan() || r <= 1e-150 || r >= 1e150 {
        r = x.hypot(y);
        if r == 0.0 {
            return (1.0, 0.0, 0.0);
        }
    }
    (x / r, y / r, r)
}

/// The decoupled components of K φ = λ M φ: the connected components of the
/// graph with an edge i–j wherever K_ij, K_ji, M_ij or M_ji is nonzero, by
/// depth-first search from the smallest unvisited index (a dense problem is
/// done after its first row). Leaves `root[i]` = the smallest index of i's
/// component and returns the number of components.
fn decoupled_components(
    k: &[f64],
    m: &[f64],
    n: usize,
    root: &mut Vec<usize>,
    stack: &mut Vec<usize>,
) -> usize {
    root.clear();
    root.resize(n, usize::MAX);
    let mut count = 0;
    for start in 0..n {
        if root[start] != usize::MAX {
            continue;
        }
        count += 1;
        root[start] = start;
        stack.clear();
        stack.push(start);
        while let Some(i) = stack.pop() {
            for j in 0..n {
                if root[j] == usize::MAX {
                    let (a, b) = (i * n + j, j * n + i);
                    if k[a] != 0.0 || k[b] != 0.0 || m[a] != 0.0 || m[b] != 0.0 {
                        root[j] = start;
                        stack.push(j);
                    }
                }
            }
        }
    }
    count
}

/// The decoupled blocks given the `root` of [`decoupled_components`]
/// (each component's indices ascending; components ordered by their
/// smallest index). One component: the problem does not decouple.
fn blocks_of(root: &[usize]) -> Vec<Vec<usize>> {
    let n = root.len();
    let mut blocks: Vec<Vec<usize>> = Vec::new();
    let mut block_of = vec![usize::MAX; n];
    for i in 0..n {
        let r = root[i];
        if block_of[r] == usize::MAX {
            block_of[r] = blocks.len();
            blocks.push(Vec::new());
        }
        blocks[block_of[r]].push(i);
    }
    blocks
}

/// The rows and columns `idx` of the row-major n×n `a`.
fn sub_matrix(a: &[f64], n: usize, idx: &[usize]) -> Vec<f64> {
    idx.iter()
        .flat_map(|&i| idx.iter().map(move |&j| a[i * n + j]))
        .collect()
}

/// Generalised symmetric eigenproblem K φ = λ M φ by Cholesky reduction.
///
/// Contract: `k`, `m` row-major n×n; their symmetric parts ½(A + Aᵀ) are
/// used; M must be positive definite (Err otherwise). Returns the eigenvalues
/// λ = ω² [rad²/s²] ascending and the shapes as the columns of a row-major
/// n×n matrix (shape j = column j), M-orthonormal (ΦᵀMΦ = I to round-off).
/// Method ([`EigenWorkspace`]): M = L Lᵀ, A = L⁻¹ K L⁻ᵀ (exactly
/// symmetric), Householder tridiagonalisation A = Q T Qᵀ, implicit
/// symmetric QR with Wilkinson shifts T = W Λ Wᵀ, Φ = L⁻ᵀ Q W.
///
/// Decoupled blocks: if K and M are block-diagonal up to a permutation
/// (exact zeros between two sets of DOFs, e.g. the in-plane and the
/// out-of-plane DOFs of a spatial mechanism moving in a plane), each block
/// is solved alone and every shape is exactly zero outside its block. A
/// degenerate eigenvalue shared by two blocks (equal in- and out-of-plane
/// bending frequencies) then has shapes of one block each, where the joint
/// solve would return an arbitrary mixture of them. Equal eigenvalues keep
/// the block order (stable sort).
pub fn symmetric_modes(k: &[f64], m: &[f64], n: usize) -> Result<(Vec<f64>, Vec<f64>), EigenError> {
    symmetric_modes_in(&mut EigenWorkspace::new(), k, m, n)
}

/// [`symmetric_modes`] with a reusable workspace (the same bits).
pub fn symmetric_modes_in(
    work: &mut EigenWorkspace,
    k: &[f64],
    m: &[f64],
    n: usize,
) -> Result<(Vec<f64>, Vec<f64>), EigenError> {
    let mut lambda = vec![0.0; n];
    let mut shapes = vec![0.0; n * n];
    symmetric_modes_into(work, k, m, n, &mut lambda, &mut shapes)?;
    Ok((lambda, shapes))
}

/// [`symmetric_modes_in`] into the caller's `lambda` (n) and `shapes`
/// (n×n; every entry written): the same bits.
pub fn symmetric_modes_into(
    work: &mut EigenWorkspace,
    k: &[f64],
    m: &[f64],
    n: usize,
    lambda: &mut [f64],
    shapes: &mut [f64],
) -> Result<(), EigenError> {
    let components = decoupled_components(k, m, n, &mut work.root, &mut work.stack);
    if components <= 1 {
        return work.connected(k, m, n, lambda, Some(shapes));
    }
    shapes.fill(0.0);
    let blocks = blocks_of(&work.root);
    let mut pairs: Vec<(f64, usize, usize)> = Vec::with_capacity(n);
    let mut solved = Vec::with_capacity(blocks.len());
    for (b, idx) in blocks.iter().enumerate() {
        let nb = idx.len();
        let (mut lam, mut phi) = (vec![0.0; nb], vec![0.0; nb * nb]);
        work.connected(
            &sub_matrix(k, n, idx),
            &sub_matrix(m, n, idx),
            nb,
            &mut lam,
            Some(&mut phi),
        )?;
        pairs.extend(lam.iter().enumerate().map(|(j, &l)| (l, b, j)));
        solved.push(phi);
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
    for (col, &(_, b, j)) in pairs.iter().enumerate() {
        let (idx, phi) = (&blocks[b], &solved[b]);
        let nb = idx.len();
        for (r, &i) in idx.iter().enumerate() {
            shapes[i * n + col] = phi[r * nb + j];
        }
    }
    for (l, p) in lambda.iter_mut().zip(&pairs) {
        *l = p.0;
    }
    Ok(())
}

/// The eigenvalues of [`symmetric_modes`] only (ascending; per decoupled
/// block as there): the same bits.
pub fn symmetric_eigenvalues(k: &[f64], m: &[f64], n: usize) -> Result<Vec<f64>, EigenError> {
    symmetric_eigenvalues_in(&mut EigenWorkspace::new(), k, m, n)
}

/// [`symmetric_eigenvalues`] with a reusable workspace (the same bits).
pub fn symmetric_eigenvalues_in(
    work: &mut EigenWorkspace,
    k: &[f64],
    m: &[f64],
    n: usize,
) -> Result<Vec<f64>, EigenError> {
    let mut ev = vec![0.0; n];
    let components = decoupled_components(k, m, n, &mut work.root, &mut work.stack);
    if components <= 1 {
        work.connected(k, m, n, &mut ev, None)?;
        return Ok(ev);
    }
    let mut at = 0;
    for idx in &blocks_of(&work.root) {
        let nb = idx.len();
        work.connected(
            &sub_matrix(k, n, idx),
            &sub_matrix(m, n, idx),
            nb,
            &mut ev[at..at + nb],
            None,
        )?;
        at += nb;
    }
    ev.sort_by(f64::total_cmp);
    Ok(ev)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matvec(a: &[f64], x: &[f64], n: usize, transpose: bool) -> Vec<f64> {
        (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| if transpose { a[j * n + i] } else { a[i * n + j] } * x[j])
                    .sum()
            })
            .collect()
    }

    #[test]
    fn lu_solves_and_transposed_solves_reproduce_rhs() {
        let n = 5;
        let a: Vec<f64> = (0..n * n)
            .map(|k| ((k * 37 % 11) as f64 - 5.0) + if k % (n + 1) == 0 { 0.5 } else { 0.0 })
            .collect();
        let b: Vec<f64> = (0..n).map(|i| i as f64 + 1.0).collect();
        let mut lu = Lu::new(n);
        lu.factor(&a).unwrap();
        let mut x = b.clone();
        lu.solve(&mut x);
        let r = matvec(&a, &x, n, false);
        let mut y = b.clone();
        lu.solve_transpose(&mut y);
        let rt = matvec(&a, &y, n, true);
        for i in 0..n {
            assert!((r[i] - b[i]).abs() < 1e-12, "{r:?}");
            assert!((rt[i] - b[i]).abs() < 1e-12, "{rt:?}");
        }
    }

    /// A block-chain matrix (blocks of 3 rows × 6 columns overlapping by 3
    /// columns, as beam elements along a chain) with its rows and columns
    /// scrambled, and its blocks.
    fn scrambled_chain(nb: usize) -> (usize, Vec<f64>, Box<Blocks>) {
        let n = 3 * nb;
        let scramble = |m: usize| {
            let mut p: Vec<usize> = (0..n).collect();
            p.sort_by_key(|&i| ((i * m) % 101, i));
            p
        };
        let (rp, cp) = (scramble(37), scramble(59));
        let mut a = vec![0.0; n * n];
        let mut blocks = Vec::new();
        for b in 0..nb {
            let rows: Vec<usize> = (3 * b..3 * b + 3).map(|i| rp[i]).collect();
            let cols: Vec<usize> = (3 * b..(3 * b + 6).min(n)).map(|j| cp[j]).collect();
            for (ri, &r) in rows.iter().enumerate() {
                for (ci, &c) in cols.iter().enumerate() {
                    let v = (((r * 31 + c * 17) % 13) as f64 - 6.0) * 0.1;
                    a[r * n + c] += v + if ci == ri { 2.0 } else { 0.0 };
                }
            }
            blocks.push((rows, cols));
        }
        (n, a, blocks.into_boxed_slice())
    }

    #[test]
    fn banded_lu_of_a_scrambled_chain_has_chain_bandwidth_and_equals_the_dense_solves() {
        let (n, a, blocks) = scrambled_chain(14);
        let ord = LuOrdering::from_blocks(n, &blocks).expect("band pays");
        let (kl, ku) = ord.bandwidths();
        // blocks of 3 × 6 in chain order: k_l ≤ 2, k_u ≤ 5 (the scrambled
        // natural order has a band of nearly n)
        assert!(kl <= 2 && ku <= 5, "k_l {kl} k_u {ku}");
        let natural = LuOrdering::with_order(n, &blocks, &[], true).unwrap();
        assert!(
            natural.kl + natural.ku > n / 2,
            "{:?}",
            natural.bandwidths()
        );
        let mut dense = Lu::new(n);
        let mut band = Lu::with_ordering(&ord);
        assert!(band.is_banded() && !dense.is_banded());
        dense.factor(&a).unwrap();
        band.factor(&a).unwrap();
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin() + 0.5).collect();
        for transpose in [false, true] {
            let (mut x, mut y) = (b.clone(), b.clone());
            if transpose {
                dense.solve_transpose(&mut x);
                band.solve_transpose(&mut y);
            } else {
                dense.solve(&mut x);
                band.solve(&mut y);
            }
            let r = matvec(&a, &y, n, transpose);
            let xmax = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for i in 0..n {
                assert!((r[i] - b[i]).abs() < 1e-12, "residual {transpose} {i}");
                assert!((x[i] - y[i]).abs() <= 1e-13 * xmax, "dense vs band {i}");
            }
        }
    }

    /// Every column of `solve_many` / `solve_transpose_many` against the
    /// single-vector solve of that column, bit for bit.
    fn assert_many_equals_single(lu: &Lu<f64>, n: usize, k: usize) {
        let b: Vec<f64> = (0..n * k)
            .map(|i| ((i * 7919 % 113) as f64 - 56.0) * 0.013 + (i % 3) as f64)
            .collect();
        for transpose in [false, true] {
            let mut many = b.clone();
            if transpose {
                lu.solve_transpose_many(&mut many, k);
            } else {
                lu.solve_many(&mut many, k);
            }
            for c in 0..k {
                let mut x: Vec<f64> = (0..n).map(|i| b[i * k + c]).collect();
                if transpose {
                    lu.solve_transpose(&mut x);
                } else {
                    lu.solve(&mut x);
                }
                for i in 0..n {
                    assert_eq!(
                        many[i * k + c].to_bits(),
                        x[i].to_bits(),
                        "n {n} k {k} transpose {transpose} ({i}, {c})"
                    );
                }
            }
        }
    }

    #[test]
    fn multi_rhs_solves_give_the_single_solves_bits_dense_small_general_and_banded() {
        // dense: n ≤ SMALL_MAX (its own loops) and beyond, with pivoting
        for n in [1, 3, 7, SMALL_MAX, SMALL_MAX + 5] {
            let a: Vec<f64> = (0..n * n)
                .map(|k| ((k * 37 % 11) as f64 - 5.0) + if k % (n + 1) == 0 { 0.5 } else { 0.0 })
                .collect();
            let mut lu = Lu::new(n);
            lu.factor(&a).expect("nonsingular");
            for k in [1, 2, 5] {
                assert_many_equals_single(&lu, n, k);
            }
        }
        // banded, rows and columns reordered
        let (n, a, blocks) = scrambled_chain(14);
        let ord = LuOrdering::from_blocks(n, &blocks).unwrap();
        let mut band = Lu::with_ordering(&ord);
        band.factor(&a).unwrap();
        for k in [1, 4, 9] {
            assert_many_equals_single(&band, n, k);
        }
    }

    #[test]
    fn banded_lu_derivative_is_the_dual_solve_of_the_perturbed_matrix() {
        use super::super::scalar::Dual;
        let (n, a, blocks) = scrambled_chain(14);
        let ord = LuOrdering::from_blocks(n, &blocks).unwrap();
        // A(ε) = A + ε A′ with A′ on the pattern: d/dε x = −A⁻¹ A′ x
        let ad: Vec<Dual> = a
            .iter()
            .enumerate()
            .map(|(k, &v)| {
                Dual::new(
                    v,
                    if v != 0.0 {
                        ((k % 7) as f64) * 0.01
                    } else {
                        0.0
                    },
                )
            })
            .collect();
        let mut lu = Lu::<Dual>::with_ordering(&ord);
        lu.factor(&ad).unwrap();
        let mut x: Vec<Dual> = (0..n).map(|i| Dual::new(1.0 + i as f64, 0.0)).collect();
        lu.solve(&mut x);
        let h = 1e-6;
        let solve_at = |e: f64| {
            let ae: Vec<f64> = ad.iter().map(|v| v.re + e * v.du).collect();
            let mut l = Lu::new(n);
            l.factor(&ae).unwrap();
            let mut y: Vec<f64> = (0..n).map(|i| 1.0 + i as f64).collect();
            l.solve(&mut y);
            y
        };
        let (p, m) = (solve_at(h), solve_at(-h));
        for i in 0..n {
            let fd = (p[i] - m[i]) / (2.0 * h);
            assert!(
                (x[i].du - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                "{i}: {} {fd}",
                x[i].du
            );
        }
    }

    #[test]
    fn banded_lu_reports_the_singular_original_column() {
        // a 14-block chain whose column 4 (original numbering) is zero
        let (n, mut a, blocks) = scrambled_chain(14);
        for i in 0..n {
            a[i * n + 4] = 0.0;
        }
        let ord = LuOrdering::from_blocks(n, &blocks).unwrap();
        let mut lu = Lu::<f64>::with_ordering(&ord);
        assert_eq!(lu.factor(&a), Err(4));
    }

    #[test]
    fn small_dense_lu_gives_the_bits_of_the_general_loops_for_every_n_up_to_one_past_small_max() {
        // pseudo-random matrices (xorshift), with zeros (the f = 0 skip),
        // pivoting, a singular case (two equal rows) and both pivot tests;
        // n up to one past the fixed sizes (there both paths are general)
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let mut fast_ran = 0;
        for n in 1..=SMALL_MAX + 1 {
            for case in 0..4 {
                let mut a: Vec<f64> = (0..n * n).map(|_| next()).collect();
                if case == 1 {
                    for (e, v) in a.iter_mut().enumerate() {
                        if e % 3 == 0 {
                            *v = 0.0;
                        }
                    }
                }
                if case == 2 && n > 1 {
                    let row: Vec<f64> = a[..n].to_vec();
                    a[n..2 * n].copy_from_slice(&row);
                }
                let tol = if case == 3 {
                    PivotTol::Absolute(0.0)
                } else {
                    PivotTol::Relative(DEFAULT_RATIO)
                };
                let b: Vec<f64> = (0..n).map(|_| next()).collect();
                let mut lu = Lu::<f64>::new(n);
                let r1 = lu.factor_with(&a, tol);
                // the general loops on the same copy and pivot threshold
                let (mut a2, mut at2, mut p2) = (a.clone(), vec![0.0; n * n], vec![0; n]);
                let tiny = match tol {
                    PivotTol::Relative(r) => {
                        r * a
                            .iter()
                            .fold(0.0f64, |m, v| m.max(v.abs()))
                            .max(f64::MIN_POSITIVE)
                    }
                    PivotTol::Absolute(t) => t,
                };
                let absolute = matches!(tol, PivotTol::Absolute(_));
                let r2 = Lu::factor_general(n, &mut a2, &mut at2, &mut p2, tiny, absolute);
                assert_eq!(r1, r2, "n = {n}, case {case}");
                if case == 2 && n > 1 {
                    assert!(r1.is_err(), "n = {n}: two equal rows are singular");
                }
                if r1.is_err() {
                    continue;
                }
                let Factors::Dense { a: a1, .. } = &lu.f else {
                    panic!("dense")
                };
                assert_eq!(lu.piv, p2, "n = {n}, case {case}");
                assert_eq!(bits(a1), bits(&a2), "n = {n}, case {case}");
                let (mut x1, mut x2) = (b.clone(), b.clone());
                lu.solve(&mut x1);
                Lu::solve_general(n, &at2, &p2, &mut x2);
                assert_eq!(bits(&x1), bits(&x2), "n = {n}, case {case}");
                // and it is a solution, with pivoting somewhere
                let r = matvec(&a, &x1, n, false);
                for i in 0..n {
                    assert!(
                        (r[i] - b[i]).abs() < 1e-8,
                        "n = {n}: residual {}",
                        r[i] - b[i]
                    );
                }
                fast_ran +=
                    usize::from(n <= SMALL_MAX && p2.iter().enumerate().any(|(k, &p)| p != k));
            }
        }
        assert!(fast_ran > SMALL_MAX, "pivoting small cases {fast_ran}");
    }

    #[test]
    fn lu_reports_the_singular_column() {
        let a = [1.0, 2.0, 2.0, 4.0];
        let mut lu = Lu::<f64>::new(2);
        assert_eq!(lu.factor(&a), Err(1));
    }

    #[test]
    fn absolute_pivot_test_refuses_only_what_its_threshold_says_dense_and_banded() {
        // diag(1, 1e-15): refused relative to max|A| (1e-13), accepted with
        // the absolute threshold 0 and solved exactly (x = A⁻¹ b by hand)
        let a = [1.0, 0.0, 0.0, 1e-15];
        let ord = LuOrdering {
            n: 2,
            kl: 1,
            ku: 0,
            rows: Perm::new(vec![0, 1]),
            cols: Perm::new(vec![0, 1]),
        };
        for mut lu in [Lu::<f64>::new(2), Lu::with_ordering(&ord)] {
            assert_eq!(lu.factor(&a), Err(1));
            assert_eq!(lu.factor_with(&a, PivotTol::Absolute(1e-15)), Err(1));
            lu.factor_with(&a, PivotTol::Absolute(0.0)).unwrap();
            let mut b = [3.0, 2e-15];
            lu.solve(&mut b);
            assert_eq!(b, [3.0, 2.0]);
            // an infinite pivot fails the absolute test; a larger ratio refuses more
            let inf = [f64::INFINITY, 0.0, 0.0, 1.0];
            assert_eq!(lu.factor_with(&inf, PivotTol::Absolute(0.0)), Err(0));
            let c = [1.0, 0.0, 0.0, 1e-3];
            assert_eq!(lu.factor_with(&c, PivotTol::Relative(1e-2)), Err(1));
            assert!(lu.factor_with(&c, PivotTol::Relative(1e-4)).is_ok());
        }
    }

    /// Deterministic pseudo-random numbers in [−1, 1) (xorshift64*).
    fn uniform(state: &mut u64) -> f64 {
        *state ^= *state >> 12;
        *state ^= *state << 25;
        *state ^= *state >> 27;
        let r = state.wrapping_mul(0x2545_f491_4f6c_dd1d);
        (r >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    /// A random symmetric n×n (row-major) with a spread spectrum; positive
    /// definite (B Bᵀ + shift I) if `definite`, else indefinite.
    fn random_symmetric(n: usize, definite: bool, state: &mut u64) -> Vec<f64> {
        let b: Vec<f64> = (0..n * n).map(|_| uniform(state)).collect();
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                a[i * n + j] = if definite {
                    (0..n).map(|l| b[i * n + l] * b[j * n + l]).sum::<f64>()
                        + if i == j { 0.1 * (1 + i) as f64 } else { 0.0 }
                } else {
                    (b[i * n + j] + b[j * n + i]) * (1.0 + (i * j) as f64)
                };
            }
        }
        a
    }

    /// The eigenvalues and shapes of K φ = λ M φ by nalgebra (Cholesky
    /// reduction and `SymmetricEigen`), ascending: the reference.
    fn nalgebra_modes(k: &[f64], m: &[f64], n: usize) -> (Vec<f64>, nalgebra::DMatrix<f64>) {
        use nalgebra::{Cholesky, DMatrix, SymmetricEigen};
        let kk = DMatrix::from_row_slice(n, n, k);
        let l = Cholesky::new(DMatrix::from_row_slice(n, n, m)).unwrap().l();
        let linv = l.clone().try_inverse().unwrap();
        let a = &linv * kk * linv.transpose();
        let eig = SymmetricEigen::new(0.5 * (&a + a.transpose()));
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&x, &y| eig.eigenvalues[x].total_cmp(&eig.eigenvalues[y]));
        let y = DMatrix::from_fn(n, n, |i, j| eig.eigenvectors[(i, order[j])]);
        (
            order.iter().map(|&i| eig.eigenvalues[i]).collect(),
            linv.transpose() * y,
        )
    }

    #[test]
    fn modes_of_random_pairs_agree_with_nalgebra_have_small_residuals_and_are_m_orthonormal() {
        let mut state = 0x9e37_79b9_7f4a_7c15;
        let mut work = EigenWorkspace::new();
        let mut cases = 0;
        for n in [1, 2, 3, 4, 5, 8, 16, 17, 33, 60] {
            for kind in 0..3 {
                let m = random_symmetric(n, true, &mut state);
                // K positive definite, indefinite, or K = M (all λ = 1)
                let k = match kind {
                    0 => random_symmetric(n, true, &mut state),
                    1 => random_symmetric(n, false, &mut state),
                    _ => m.clone(),
                };
                let (lam, phi) = symmetric_modes_in(&mut work, &k, &m, n).unwrap();
                let (lref, phiref) = nalgebra_modes(&k, &m, n);
                let scale = lam.iter().fold(0.0f64, |s, l| s.max(l.abs()));
                let knorm = k.iter().fold(0.0f64, |s, x| s.max(x.abs())) * n as f64;
                let mnorm = m.iter().fold(0.0f64, |s, x| s.max(x.abs())) * n as f64;
                for j in 0..n {
                    assert!(
                        (lam[j] - lref[j]).abs() <= 1e-12 * scale,
                        "n = {n}, kind {kind}: λ{j} = {} vs nalgebra {}",
                        lam[j],
                        lref[j]
                    );
                    if j > 0 {
                        assert!(lam[j] >= lam[j - 1], "ascending");
                    }
                    let col: Vec<f64> = (0..n).map(|i| phi[i * n + j]).collect();
                    let (kphi, mphi) = (matvec(&k, &col, n, false), matvec(&m, &col, n, false));
                    let norm = col.iter().fold(0.0f64, |s, x| s.max(x.abs()));
                    for i in 0..n {
                        let r = kphi[i] - lam[j] * mphi[i];
                        assert!(
                            r.abs() <= 1e-13 * (knorm + lam[j].abs() * mnorm) * norm,
                            "n = {n}, kind {kind}: residual {r} of mode {j}"
                        );
                    }
                    for l in 0..n {
                        let colj: Vec<f64> = (0..n).map(|i| phi[i * n + l]).collect();
                        let g: f64 = mphi.iter().zip(&colj).map(|(a, b)| a * b).sum();
                        let want = if j == l { 1.0 } else { 0.0 };
                        assert!((g - want).abs() < 1e-12, "n = {n}, kind {kind}: ΦᵀMΦ {g}");
                    }
                    // a simple, well separated eigenvalue: the same shape up
                    // to its sign
                    let gap = (0..n)
                        .filter(|&i| i != j)
                        .fold(f64::INFINITY, |g, i| g.min((lam[i] - lam[j]).abs()));
                    if gap > 1e-3 * scale {
                        let dir: f64 = (0..n).map(|i| col[i] * mphi[i]).sum::<f64>().signum();
                        let sgn = (0..n)
                            .map(|i| phiref[(i, j)] * mphi[i])
                            .sum::<f64>()
                            .signum()
                            * dir;
                        for i in 0..n {
                            assert!(
                                (col[i] - sgn * phiref[(i, j)]).abs() <= 1e-9 * norm,
                                "n = {n}, kind {kind}: shape {j}"
                            );
                        }
                        cases += 1;
                    }
                }
                let ev = symmetric_eigenvalues_in(&mut work, &k, &m, n).unwrap();
                assert_eq!(bits(&ev), bits(&lam), "n = {n}: eigenvalues only");
            }
        }
        assert!(cases > 100, "compared shapes {cases}");
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn a_reused_workspace_gives_the_bits_of_a_fresh_one() {
        let mut state = 7;
        let mut work = EigenWorkspace::new();
        let (k40, m40) = (
            random_symmetric(40, true, &mut state),
            random_symmetric(40, true, &mut state),
        );
        let (k9, m9) = (
            random_symmetric(9, false, &mut state),
            random_symmetric(9, true, &mut state),
        );
        symmetric_modes_in(&mut work, &k40, &m40, 40).unwrap();
        let (l1, p1) = symmetric_modes_in(&mut work, &k9, &m9, 9).unwrap();
        let (l2, p2) = symmetric_modes(&k9, &m9, 9).unwrap();
        assert_eq!((bits(&l1), bits(&p1)), (bits(&l2), bits(&p2)));
    }

    #[test]
    fn a_scaled_problem_has_the_scaled_spectrum_at_the_ends_of_the_f64_range_and_nan_is_an_error() {
        let k0 = [2.0, 1.0, 1.0, 1.0, 3.0, 1.0, 1.0, 1.0, 4.0];
        let m = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let (lam0, phi0) = symmetric_modes(&k0, &m, 3).unwrap();
        // the roots of det(K − λI) = λ³ − 9λ² + 23λ − 17 (independent of the solver)
        for &l in &lam0 {
            let p = ((l - 9.0) * l + 23.0) * l - 17.0;
            assert!(p.abs() < 1e-12, "λ = {l}: p(λ) = {p}");
        }
        for s in [1e-200, 1e-160, 1e-100, 3.0, 1e100, 1e160, 1e200] {
            let k: Vec<f64> = k0.iter().map(|v| v * s).collect();
            let (lam, phi) = symmetric_modes(&k, &m, 3).unwrap();
            for (a, b) in lam.iter().zip(&lam0) {
                assert!((a / s - b).abs() < 1e-13 * b, "scale {s:e}: {a:e} vs {b}");
            }
            for (a, b) in phi.iter().zip(&phi0) {
                assert!((a - b).abs() < 1e-13, "scale {s:e}: shapes");
            }
            assert_eq!(symmetric_eigenvalues(&k, &m, 3).unwrap(), lam);
        }
        // a power of two keeps the bits
        let k: Vec<f64> = k0.iter().map(|v| v * 1024.0).collect();
        let (lam, phi) = symmetric_modes(&k, &m, 3).unwrap();
        assert!(lam.iter().zip(&lam0).all(|(a, b)| *a == 1024.0 * b));
        assert_eq!(phi, phi0);
        let mut bad = k0;
        bad[1] = f64::NAN;
        bad[3] = f64::NAN;
        assert_eq!(
            symmetric_modes(&bad, &m, 3).unwrap_err(),
            EigenError::NotConverged
        );
        bad[1] = f64::INFINITY;
        bad[3] = f64::INFINITY;
        assert_eq!(
            symmetric_eigenvalues(&bad, &m, 3).unwrap_err(),
            EigenError::NotConverged
        );
    }

    #[test]
    fn bar_with_consistent_mass_has_the_analytic_spectrum_and_sine_shapes() {
        // fixed-fixed bar of n+1 linear elements: K = k tridiag(−1, 2, −1),
        // M = (m/6) tridiag(1, 4, 1); both diagonalised by sin(i j θ),
        // θ = π/(n+1): λ_j = 6 (k/m) (1 − cos jθ) / (2 + cos jθ)
        let (kb, mb) = (5.0e3, 0.3);
        for n in [6, 16, 40] {
            let mut kk = vec![0.0; n * n];
            let mut mm = vec![0.0; n * n];
            for i in 0..n {
                kk[i * n + i] = 2.0 * kb;
                mm[i * n + i] = 4.0 * mb / 6.0;
                if i + 1 < n {
                    kk[i * n + i + 1] = -kb;
                    kk[(i + 1) * n + i] = -kb;
                    mm[i * n + i + 1] = mb / 6.0;
                    mm[(i + 1) * n + i] = mb / 6.0;
                }
            }
            let (lam, phi) = symmetric_modes(&kk, &mm, n).unwrap();
            let theta = std::f64::consts::PI / (n + 1) as f64;
            for j in 0..n {
                let c = ((j + 1) as f64 * theta).cos();
                let exact = 6.0 * kb / mb * (1.0 - c) / (2.0 + c);
                assert!(
                    (lam[j] - exact).abs() <= 1e-13 * lam[n - 1],
                    "n = {n}: λ{j} = {} vs {exact}",
                    lam[j]
                );
                let s: Vec<f64> = (0..n)
                    .map(|i| ((i + 1) as f64 * (j + 1) as f64 * theta).sin())
                    .collect();
                let ratio = phi[j] / s[0];
                for i in 0..n {
                    assert!(
                        (phi[i * n + j] - ratio * s[i]).abs() <= 1e-10 * ratio.abs(),
                        "n = {n}: shape {j} is not the sine"
                    );
                }
            }
        }
    }

    #[test]
    fn decoupled_blocks_with_shared_eigenvalues_give_shapes_of_one_block_each() {
        // two identical two-mass chains on interleaved DOFs {0, 2} and
        // {1, 3}: every eigenvalue is double; a joint solve mixes the pair
        let (k, m1, m2) = (3.0, 1.0, 2.0);
        let n = 4;
        let mut kk = vec![0.0; n * n];
        let mut mm = vec![0.0; n * n];
        for (a, b) in [(0, 2), (1, 3)] {
            kk[a * n + a] = 2.0 * k;
            kk[a * n + b] = -k;
            kk[b * n + a] = -k;
            kk[b * n + b] = k;
            mm[a * n + a] = m1;
            mm[b * n + b] = m2;
        }
        let mut root = Vec::new();
        assert_eq!(
            decoupled_components(&kk, &mm, n, &mut root, &mut Vec::new()),
            2
        );
        assert_eq!(blocks_of(&root), vec![vec![0, 2], vec![1, 3]]);
        let (lam, phi) = symmetric_modes(&kk, &mm, n).unwrap();
        let r = 17f64.sqrt();
        let expect = [5.0 - r, 5.0 - r, 5.0 + r, 5.0 + r].map(|v| k * v / 4.0);
        for j in 0..n {
            assert!((lam[j] - expect[j]).abs() < 1e-14, "{lam:?}");
            // exactly zero outside one block
            let on = |b: [usize; 2]| b.iter().any(|&i| phi[i * n + j] != 0.0);
            assert!(on([0, 2]) != on([1, 3]), "shape {j} mixes the blocks");
            for l in 0..n {
                let g: f64 = (0..n)
                    .map(|i| phi[i * n + j] * mm[i * n + i] * phi[i * n + l])
                    .sum();
                assert!((g - if j == l { 1.0 } else { 0.0 }).abs() < 1e-14);
            }
        }
        assert_eq!(symmetric_eigenvalues(&kk, &mm, n).unwrap(), lam);
    }

    #[test]
    fn generalised_eigenpairs_of_a_two_mass_chain_are_analytic_and_m_orthonormal() {
        // masses m1 = 1, m2 = 2 on springs k: K = k[[2, −1], [−1, 1]],
        // det(K − λM) = 0: 2λ² − 5kλ + k² = 0, λ = k(5 ∓ √17)/4
        let k = 3.0;
        let kk = [2.0 * k, -k, -k, k];
        let m = [1.0, 0.0, 0.0, 2.0];
        let (lam, phi) = symmetric_modes(&kk, &m, 2).unwrap();
        let r = 17f64.sqrt();
        assert!((lam[0] - k * (5.0 - r) / 4.0).abs() < 1e-14);
        assert!((lam[1] - k * (5.0 + r) / 4.0).abs() < 1e-14);
        assert_eq!(symmetric_eigenvalues(&kk, &m, 2).unwrap(), lam);
        for a in 0..2 {
            for b in 0..2 {
                let g: f64 = (0..2)
                    .map(|i| phi[i * 2 + a] * m[i * 2 + i] * phi[i * 2 + b])
                    .sum();
                assert!(
                    (g - if a == b { 1.0 } else { 0.0 }).abs() < 1e-14,
                    "ΦᵀMΦ {g}"
                );
            }
        }
        assert_eq!(
            symmetric_modes(&kk, &[1.0, 0.0, 0.0, -1.0], 2).unwrap_err(),
            EigenError::MassNotPositiveDefinite
        );
    }
}
