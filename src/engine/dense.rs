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
    a: Vec<T>,
    piv: Vec<usize>,
}

impl<T: Scalar> Lu<T> {
    pub fn new(n: usize) -> Self {
        Lu {
            n,
            a: vec![T::zero(); n * n],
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
        Ok(())
    }

    /// b ← A⁻¹ b.
    pub fn solve(&self, b: &mut [T]) {
        let n = self.n;
        let a = &self.a;
        for k in 0..n {
            b.swap(k, self.piv[k]);
        }
        for i in 0..n {
            let mut s = b[i];
            for j in 0..i {
                s -= a[i * n + j] * b[j];
            }
            b[i] = s;
        }
        for i in (0..n).rev() {
            let mut s = b[i];
            for j in i + 1..n {
                s -= a[i * n + j] * b[j];
            }
            b[i] = s / a[i * n + i];
        }
    }

    /// b ← A⁻ᵀ b.
    pub fn solve_transpose(&self, b: &mut [T]) {
        let n = self.n;
        let a = &self.a;
        // Uᵀ y = b
        for i in 0..n {
            let mut s = b[i];
            for j in 0..i {
                s -= a[j * n + i] * b[j];
            }
            b[i] = s / a[i * n + i];
        }
        // Lᵀ z = y
        for i in (0..n).rev() {
            let mut s = b[i];
            for j in i + 1..n {
                s -= a[j * n + i] * b[j];
            }
            b[i] = s;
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
