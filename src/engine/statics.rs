//! Statics: Newton on R(q, 0, 0, t) = 0 with the stiffness tangent
//! K = ∂R/∂q, stepping the constant loads (and gravity) from 0 to 1 in equal
//! increments (halving an increment whose Newton solve fails).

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
