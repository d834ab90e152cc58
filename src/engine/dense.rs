//! A small dense LU with partial pivoting, generic over [`Scalar`].
//!
//! Contract: [`Lu::factor`] computes P A = L U of a square row-major matrix
//! (pivoting on the value part); it fails with the column whose pivot is
//! below `1e-13 · max|A|` (value part). `solve` and `solve_transpose` then
//! overwrite b with A⁻¹ b and A⁻ᵀ b. For dual numbers the result is the exact
//! derivative of the f64 solve. No allocation after [`Lu::new`].

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use super::scalar::Scalar;

#[derive(Clone, Debug)]
pub struct Lu<T> {
    n: usize,
    /// L\U packed, row-major (unit diagonal of L implied).
    a: Vec<T>,
    /// The same factors transposed (columns contiguous), for the
    /// column-oriented (axpy, vectorisable) forward and back substitution.
    at: Vec<T>,
    piv: Vec<usize>,
}

impl<T: Scalar> Lu<T> {
    pub fn new(n: usize) -> Self {
        Lu {
            n,
            a: vec![T::zero(); n * n],
            at: vec![T::zero(); n * n],
            piv: vec![0; n],
        }
    }

    pub fn n(&self) -> usize {
        self.n
    }

    /// Factor `a` (n×n row-major). Err(column) if numerically singular.
    pub fn factor(&mut self, a: &[T]) -> Result<(), usize> {
        let n = self.n;
        self.a.copy_from_slice(&a[..n * n]);
        let amax = self.a.iter().fold(0.0f64, |m, v| m.max(v.re().abs()));
        let tiny = 1e-13 * amax.max(f64::MIN_POSITIVE);
        let a = &mut self.a;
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
            if best.is_nan() || best <= tiny {
                return Err(k);
            }
            self.piv[k] = p;
            if p != k {
                for j in 0..n {
                    a.swap(k * n + j, p * n + j);
                }
            }
            let d = a[k * n + k];
            for i in k + 1..n {
                let f = a[i * n + k] / d;
                a[i * n + k] = f;
                if f.re() != 0.0 || f != T::zero() {
                    for j in k + 1..n {
                        let v = a[k * n + j];
                        a[i * n + j] -= f * v;
                    }
                }
            }
        }
        for i in 0..n {
            for j in 0..n {
                self.at[j * n + i] = self.a[i * n + j];
            }
        }
        Ok(())
    }

    /// b ← A⁻¹ b (column-oriented substitutions: contiguous axpy updates).
    pub fn solve(&self, b: &mut [T]) {
        let n = self.n;
        let at = &self.at;
        for k in 0..n {
            b.swap(k, self.piv[k]);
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

    /// b ← A⁻ᵀ b (row-oriented axpy updates on the packed factors).
    pub fn solve_transpose(&self, b: &mut [T]) {
        let n = self.n;
        let a = &self.a;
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

    #[test]
    fn lu_reports_the_singular_column() {
        let a = [1.0, 2.0, 2.0, 4.0];
        let mut lu = Lu::<f64>::new(2);
        assert_eq!(lu.factor(&a), Err(1));
    }
}
