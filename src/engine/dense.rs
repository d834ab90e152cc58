//! Dense numerics of the engine, perturbation and AMI: a small LU with
//! partial pivoting, generic over [`Scalar`] ([`Lu`]), and the one symmetric
//! generalised eigensolver by Cholesky reduction ([`symmetric_modes`],
//! [`symmetric_eigenvalues`]).
//!
//! LU:
//! Contract: [`Lu::factor`] computes P A = L U of a square row-major matrix
//! (pivoting on the value part); it fails with the column whose pivot is
//! below `1e-13 · max|A|` (value part). `solve` and `solve_transpose` then
//! overwrite b with A⁻¹ b and A⁻ᵀ b. For dual numbers the result is the exact
//! derivative of the f64 solve. No allocation after [`Lu::new`].

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::fmt;

use nalgebra::{Cholesky, DMatrix, SymmetricEigen};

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

/// Why the generalised eigenproblem K φ = λ M φ cannot be reduced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EigenError {
    /// M is not positive definite.
    MassNotPositiveDefinite,
    /// A triangular solve with the Cholesky factor failed.
    SingularFactor,
}

impl fmt::Display for EigenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            EigenError::MassNotPositiveDefinite => "mass matrix is not positive definite",
            EigenError::SingularFactor => "singular Cholesky factor",
        })
    }
}

impl std::error::Error for EigenError {}

/// The reduction of K φ = λ M φ: M = L Lᵀ and A = L⁻¹ K L⁻ᵀ (symmetrised),
/// from the symmetric parts ½(X + Xᵀ) of the row-major n×n `k`, `m`.
fn reduce(k: &[f64], m: &[f64], n: usize) -> Result<(DMatrix<f64>, DMatrix<f64>), EigenError> {
    let ks = DMatrix::from_fn(n, n, |i, j| 0.5 * (k[i * n + j] + k[j * n + i]));
    let ms = DMatrix::from_fn(n, n, |i, j| 0.5 * (m[i * n + j] + m[j * n + i]));
    let chol = Cholesky::new(ms).ok_or(EigenError::MassNotPositiveDefinite)?;
    let l = chol.l();
    let a1 = l
        .solve_lower_triangular(&ks)
        .ok_or(EigenError::SingularFactor)?;
    let a = l
        .solve_lower_triangular(&a1.transpose())
        .ok_or(EigenError::SingularFactor)?;
    Ok((l, 0.5 * (&a + a.transpose())))
}

/// Generalised symmetric eigenproblem K φ = λ M φ by Cholesky reduction.
///
/// Contract: `k`, `m` row-major n×n; their symmetric parts ½(A + Aᵀ) are
/// used; M must be positive definite (Err otherwise). Returns the eigenvalues
/// λ = ω² [rad²/s²] ascending and the shapes as the columns of a row-major
/// n×n matrix (shape j = column j), M-orthonormal (ΦᵀMΦ = I to round-off).
/// Method: M = L Lᵀ, A = L⁻¹ K L⁻ᵀ (symmetrised), A = Y Λ Yᵀ (nalgebra
/// `SymmetricEigen`), Φ = L⁻ᵀ Y.
pub fn symmetric_modes(k: &[f64], m: &[f64], n: usize) -> Result<(Vec<f64>, Vec<f64>), EigenError> {
    let (l, a) = reduce(k, m, n)?;
    let eig = SymmetricEigen::new(a);
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&x, &y| eig.eigenvalues[x].total_cmp(&eig.eigenvalues[y]));
    let y = DMatrix::from_fn(n, n, |i, j| eig.eigenvectors[(i, order[j])]);
    let phi = l
        .transpose()
        .solve_upper_triangular(&y)
        .ok_or(EigenError::SingularFactor)?;
    let lambda = order.iter().map(|&i| eig.eigenvalues[i]).collect();
    let mut shapes = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            shapes[i * n + j] = phi[(i, j)];
        }
    }
    Ok((lambda, shapes))
}

/// The eigenvalues of [`symmetric_modes`] only (ascending).
pub fn symmetric_eigenvalues(k: &[f64], m: &[f64], n: usize) -> Result<Vec<f64>, EigenError> {
    let (_, a) = reduce(k, m, n)?;
    let mut ev: Vec<f64> = SymmetricEigen::new(a).eigenvalues.iter().copied().collect();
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

    #[test]
    fn lu_reports_the_singular_column() {
        let a = [1.0, 2.0, 2.0, 4.0];
        let mut lu = Lu::<f64>::new(2);
        assert_eq!(lu.factor(&a), Err(1));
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
