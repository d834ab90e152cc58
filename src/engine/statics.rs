//! Statics: Newton on R(q, 0, 0, t) = 0 with the stiffness tangent
//! K = ∂R/∂q, stepping the constant loads (and gravity) from 0 to 1 in equal
//! increments (halving an increment whose Newton solve fails)
//! ([`solve_static`]); the static start of a plant from a given
//! configuration with DOF springs, held DOFs and neutral DOFs held
//! ([`nonlinear_static`], [`linear_static`], [`constrained_static`]; contract in
//! [`crate::perturbation::statics`]).

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use super::dense::Lu;
use super::dynamics::{tangent_parts, Evaluator, Inputs, Tangent, TangentWork};
use super::integrate::SimError;
use super::model::Mechanism;

/// Controls of the static solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StaticOptions {
    /// Number of equal load increments (≥ 1).
    pub load_steps: usize,
    /// Converged when every |Δq_k| ≤ tol·(1 + |q_k|).
    pub tol: f64,
    pub max_iterations: usize,
}

impl Default for StaticOptions {
    fn default() -> Self {
        StaticOptions {
            load_steps: 1,
            tol: 1e-12,
            max_iterations: 30,
        }
    }
}

/// A static equilibrium.
#[derive(Clone, Debug, PartialEq)]
pub struct StaticSolution {
    pub q: Vec<f64>,
    /// Nodal coordinates x (n_coords).
    pub x: Vec<f64>,
    /// Stress resultants σ of all deformations (reactions included).
    pub stresses: Vec<f64>,
    /// Total Newton iterations.
    pub iterations: usize,
}

/// Static equilibrium under the constant loads at time t (prescribed
/// deformations at their values e_p(t)), actuator inputs u.
pub fn solve_static(
    mech: &Mechanism,
    t: f64,
    u: &[f64],
    opts: StaticOptions,
) -> Result<StaticSolution, SimError> {
    let n = mech.n_dofs();
    let mut ev = Evaluator::<f64>::new(mech);
    let mut tw = TangentWork::new(mech);
    let mut tan = Tangent::new(n);
    let mut lu = Lu::new(n);
    let mut q = vec![0.0; n];
    let zero = vec![0.0; n];
    let mut r = vec![0.0; n];
    let mut q_ok = q.clone();
    let mut x_ok = ev.kin.x.clone();
    let mut s_done = 0.0;
    let mut ds = 1.0 / opts.load_steps.max(1) as f64;
    let mut total = 0;
    while s_done < 1.0 {
        let s = (s_done + ds).min(1.0);
        let inp = Inputs {
            t,
            u,
            load_scale: s,
        };
        let mut ok = false;
        for _ in 0..opts.max_iterations {
            ev.residual(mech, &q, &zero, &zero, inp, &mut r)?;
            tangent_parts(
                mech,
                &ev,
                &mut tw,
                &q,
                &zero,
                &zero,
                inp,
                [true, false, false],
                &mut tan,
            )?;
            lu.factor(&tan.k).map_err(|_| SimError::Singular {
                time: t,
                what: "static stiffness (unrestrained DOF or buckled)",
            })?;
            for i in 0..n {
                r[i] = -r[i];
            }
            lu.solve(&mut r);
            total += 1;
            let mut err = 0.0f64;
            for i in 0..n {
                q[i] += r[i];
                err = err.max(r[i].abs() / (1.0 + q[i].abs()));
            }
            if !err.is_finite() {
                break;
            }
            if err <= opts.tol {
                ok = true;
                break;
            }
        }
        if ok {
            s_done = s;
            q_ok.copy_from_slice(&q);
            x_ok.copy_from_slice(&ev.kin.x);
        } else {
            ds *= 0.5;
            q.copy_from_slice(&q_ok);
            ev.kin.x.copy_from_slice(&x_ok);
            if ds < 1e-6 {
                return Err(SimError::NoConvergence {
                    time: t,
                    iterations: total,
                    increment: ds,
                });
            }
        }
    }
    let inp = Inputs {
        t,
        u,
        load_scale: 1.0,
    };
    ev.residual(mech, &q, &zero, &zero, inp, &mut r)?;
    let mut stresses = vec![0.0; mech.n_free()];
    ev.stresses(&mut stresses);
    Ok(StaticSolution {
        q,
        x: ev.kin.x.clone(),
        stresses,
        iterations: total,
    })
}

/// Relative size below which a stiffness row and column count as zero
/// (a neutral DOF).
pub const NEUTRAL_RATIO: f64 = 1e-10;

/// The neutral DOFs of the n×n stiffness `k` (row-major): column below
/// [`NEUTRAL_RATIO`] · max |K| (K x does not depend on x_k: x_k is held at
/// 0 and its equation dropped; for a symmetric K the row vanishes too, and
/// a reduced model with basis rates, e.g. the AMI's K̂ = TᵀK0T + TᵀC0Ṫ +
/// TᵀM0T̈ with a constant column of T, keeps only a small residual there).
pub fn neutral_dofs(k: &[f64], n: usize) -> Vec<bool> {
    let scale = k.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    (0..n)
        .map(|i| (0..n).all(|j| k[j * n + i].abs() <= NEUTRAL_RATIO * scale))
        .collect()
}

/// Solve K x = f in place (`f` becomes x) with the `held` DOFs at x = 0
/// (their rows and columns replaced by the identity). Error: singular.
pub fn solve_held(k: &[f64], n: usize, held: &[bool], f: &mut [f64]) -> Result<(), String> {
    let mut a = k.to_vec();
    for i in 0..n {
        if held[i] {
            for j in 0..n {
                a[i * n + j] = 0.0;
                a[j * n + i] = 0.0;
            }
            a[i * n + i] = 1.0;
            f[i] = 0.0;
        }
    }
    let mut lu = Lu::new(n);
    lu.factor(&a)
        .map_err(|_| "singular static stiffness (a DOF without stiffness that is not neutral: unrestrained or buckled)".to_string())?;
    lu.solve(f);
    if f.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err("non-finite static deflection".to_string())
    }
}

/// The linear static deflection: K δq = f with the neutral DOFs of K and
/// the DOFs `hold` (length n) held (δq_k = 0, their equations dropped).
/// Returns δq. Error: singular K.
pub fn linear_static(k: &[f64], n: usize, f: &[f64], hold: &[bool]) -> Result<Vec<f64>, String> {
    let mut held = neutral_dofs(k, n);
    for (h, &x) in held.iter_mut().zip(hold) {
        *h |= x;
    }
    let mut x = f.to_vec();
    solve_held(k, n, &held, &mut x)?;
    Ok(x)
}

/// The constrained linear static problem of the r×r stiffness `k`: K z + Cᵀλ
/// = f, C z = d with the m×r constraint rows `c` (row-major; λ the
/// reactions) and their values `d` (length m), the neutral coordinates of
/// K held at z = 0 too. Solved in the null space N of the constraints (the
/// eigenvectors of CᵀC, each row normalised, with eigenvalue ≤ 1e-12 · its
/// largest, so dependent or more constraints than coordinates are allowed;
/// R the other eigenvectors, the row space): z = z_d + N y with z_d ∈ span R
/// the least-squares solution of C z_d = d (exact for consistent d) and
/// NᵀKN y = Nᵀ(f − K z_d) (y empty if N is). Returns z. Error: singular
/// NᵀKN.
pub fn constrained_static(
    k: &[f64],
    r: usize,
    f: &[f64],
    c: &[f64],
    d: &[f64],
) -> Result<Vec<f64>, String> {
    use nalgebra::{DMatrix, DVector, SymmetricEigen};
    let neutral = neutral_dofs(k, r);
    let mut rows: Vec<f64> = c.to_vec();
    let mut values: Vec<f64> = d.to_vec();
    for (i, _) in neutral.iter().enumerate().filter(|(_, &h)| h) {
        let mut e = vec![0.0; r];
        e[i] = 1.0;
        rows.extend_from_slice(&e);
        values.push(0.0);
    }
    let m = values.len();
    let cm = DMatrix::from_row_slice(m, r, &rows);
    // each row normalised (the tolerance is relative)
    let mut ctc = DMatrix::<f64>::zeros(r, r);
    for l in 0..m {
        let row = cm.row(l);
        let norm = row.norm();
        if norm > 0.0 {
            let v = row.transpose() / norm;
            ctc += &v * v.transpose();
        }
    }
    let eig = SymmetricEigen::new(ctc);
    let top = eig.eigenvalues.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let is_null =
        |i: usize| m == 0 || eig.eigenvalues[i].abs() <= 1e-12 * top.max(f64::MIN_POSITIVE);
    let basis = |null: bool| {
        let cols: Vec<usize> = (0..r).filter(|&i| is_null(i) == null).collect();
        DMatrix::from_fn(r, cols.len(), |a, j| {
            if m == 0 {
                if a == cols[j] {
                    1.0
                } else {
                    0.0
                }
            } else {
                eig.eigenvectors[(a, cols[j])]
            }
        })
    };
    let (nb, range) = (basis(true), basis(false));
    let mut zd = DVector::zeros(r);
    if values.iter().any(|&v| v != 0.0) {
        let cr = &cm * &range;
        let w = (cr.transpose() * &cr)
            .lu()
            .solve(&(cr.transpose() * DVector::from_vec(values)))
            .ok_or_else(|| "singular constraint rows".to_string())?;
        zd = &range * w;
    }
    let nn = nb.ncols();
    if nn == 0 {
        return Ok(zd.iter().copied().collect());
    }
    let km = DMatrix::from_row_slice(r, r, k);
    let kr = nb.transpose() * &km * &nb;
    let fr = nb.transpose() * (DVector::from_column_slice(f) - &km * &zd);
    let mut x: Vec<f64> = fr.iter().copied().collect();
    let held = vec![false; nn];
    let kr_rows: Vec<f64> = (0..nn * nn).map(|q| kr[(q / nn, q % nn)]).collect();
    solve_held(&kr_rows, nn, &held, &mut x)?;
    let z = nb * DVector::from_vec(x) + zd;
    Ok(z.iter().copied().collect())
}

/// The DOF restraints of [`nonlinear_static`] (each slice of length n).
#[derive(Clone, Copy, Debug)]
pub struct Restraints<'a> {
    /// Spring rates k_i [N m/rad or N/m] of the springs k_i (q_i − r_i).
    pub spring_k: &'a [f64],
    /// Spring references r_i [rad or m].
    pub spring_ref: &'a [f64],
    /// DOFs held at their start values.
    pub hold: &'a [bool],
}

/// The nonlinear static equilibrium at t [s] with actuator inputs `u`
/// [N m] and DOF springs k_i (q_i − r_i) ([`Restraints`]): Newton on
/// R(q, 0, 0, t; u) + k (q − r) = 0 from `q` (in/out), the kinematics
/// started from the nodal coordinates `x_seed`; the DOFs `hold` and the
/// neutral DOFs of the tangent at the start are held at their start values
/// (their equations dropped). Converged when max |Δq_k| / (1 + |q_k|) ≤
/// 1e-14, or accepted at the round-off floor (≤ 1e-10 after 30 iterations).
/// Returns the iterations.
pub fn nonlinear_static(
    mech: &Mechanism,
    t: f64,
    u: &[f64],
    restraints: Restraints<'_>,
    q: &mut [f64],
    x_seed: &[f64],
) -> Result<usize, String> {
    let Restraints {
        spring_k,
        spring_ref,
        hold,
    } = restraints;
    let n = mech.n_dofs();
    let mut ev = Evaluator::<f64>::new(mech);
    let mut tw = TangentWork::new(mech);
    let mut tan = Tangent::new(n);
    let zero = vec![0.0; n];
    let mut r = vec![0.0; n];
    let mut held: Option<Vec<bool>> = None;
    ev.kin.x.copy_from_slice(x_seed);
    let inp = Inputs {
        t,
        u,
        load_scale: 1.0,
    };
    let mut last = f64::INFINITY;
    for it in 1..=30 {
        ev.residual(mech, q, &zero, &zero, inp, &mut r)
            .map_err(|e| format!("static start at t = {t} s: kinematics: {e}"))?;
        tangent_parts(
            mech,
            &ev,
            &mut tw,
            q,
            &zero,
            &zero,
            inp,
            [true, false, false],
            &mut tan,
        )
        .map_err(|e| format!("static start at t = {t} s: kinematics: {e}"))?;
        for i in 0..n {
            r[i] = -(r[i] + spring_k[i] * (q[i] - spring_ref[i]));
            tan.k[i * n + i] += spring_k[i];
        }
        let h = held.get_or_insert_with(|| {
            let mut h = neutral_dofs(&tan.k, n);
            for (h, &x) in h.iter_mut().zip(hold) {
                *h |= x;
            }
            h
        });
        solve_held(&tan.k, n, h, &mut r).map_err(|e| format!("static start at t = {t} s: {e}"))?;
        let mut err = 0.0f64;
        for i in 0..n {
            q[i] += r[i];
            err = err.max(r[i].abs() / (1.0 + q[i].abs()));
        }
        if !err.is_finite() {
            return Err(format!(
                "static start at t = {t} s: the Newton iteration diverged"
            ));
        }
        if err <= 1e-14 || (err <= 1e-10 && err >= last) {
            return Ok(it);
        }
        last = err;
    }
    if last <= 1e-10 {
        Ok(30)
    } else {
        Err(format!(
            "static start at t = {t} s: no convergence in 30 Newton iterations (last relative correction {last:e})"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constrained_static_is_the_energy_minimum_on_the_constraint_and_zero_when_over_constrained() {
        // K = diag(2, 3, 4), f = (1, 1, 1), z0 = z1: 5 a = 2, 4 z2 = 1
        let k = [2.0, 0.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 4.0];
        let z = constrained_static(&k, 3, &[1.0, 1.0, 1.0], &[1.0, -1.0, 0.0], &[0.0]).unwrap();
        for (a, b) in z.iter().zip([0.4, 0.4, 0.25]) {
            assert!((a - b).abs() < 1e-14, "{z:?}");
        }
        // a dependent copy of the constraint changes nothing
        let c2 = [1.0, -1.0, 0.0, -2.0, 2.0, 0.0];
        let z2 = constrained_static(&k, 3, &[1.0, 1.0, 1.0], &c2, &[0.0; 2]).unwrap();
        assert!(z.iter().zip(&z2).all(|(a, b)| (a - b).abs() < 1e-14));
        // no constraint: K z = f
        let z3 = constrained_static(&k, 3, &[1.0, 1.0, 1.0], &[], &[]).unwrap();
        assert!((z3[1] - 1.0 / 3.0).abs() < 1e-15 && (z3[2] - 0.25).abs() < 1e-15);
        // three independent constraints on three coordinates, and four: z = 0
        let c4 = [1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0];
        assert_eq!(
            constrained_static(&k, 3, &[1.0; 3], &c4[..9], &[0.0; 3]).unwrap(),
            [0.0; 3]
        );
        assert_eq!(
            constrained_static(&k, 3, &[1.0; 3], &c4, &[0.0; 4]).unwrap(),
            [0.0; 3]
        );
    }

    #[test]
    fn constrained_static_with_constraint_values_is_the_energy_minimum_on_the_shifted_constraint() {
        // z0 − z1 = 0.5: z0 = z1 + 0.5, 2 (z1 + 0.5) + 3 z1 = 2: z1 = 0.2
        let k = [2.0, 0.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 4.0];
        let z = constrained_static(&k, 3, &[1.0; 3], &[1.0, -1.0, 0.0], &[0.5]).unwrap();
        for (a, b) in z.iter().zip([0.7, 0.2, 0.25]) {
            assert!((a - b).abs() < 1e-14, "{z:?}");
        }
        // fully constrained: z0 = 1, z1 + z2 = 2, z2 = 3
        let c = [1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0];
        let z = constrained_static(&k, 3, &[1.0; 3], &c, &[1.0, 2.0, 3.0]).unwrap();
        for (a, b) in z.iter().zip([1.0, -1.0, 3.0]) {
            assert!((a - b).abs() < 1e-13, "{z:?}");
        }
    }
}
