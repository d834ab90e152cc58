//! Modes of the linearisation: eigenpairs of (K_s, M0) restricted to the
//! flexible DOFs with the joints locked, K_s the symmetric part of
//! K0_total = ∂R/∂q. Cholesky reduction M0 = L Lᵀ, C = L⁻¹ K_s L⁻ᵀ, symmetric
//! eigen of C, φ = L⁻ᵀ y (mass-normalised: Φᵀ M0 Φ = I). A negative
//! eigenvalue ω² < 0 is reported as an instability (growth rate √(−ω²)).

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use super::dense::{symmetric_modes, EigenError};
use super::dynamics::{tangent, Evaluator, Inputs, Tangent, TangentWork};
use super::integrate::SimError;
use super::model::{DofKind, Mechanism};

/// One modal frequency.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Frequency {
    /// ω [rad/s] ≥ 0.
    Stable(f64),
    /// ω² < 0: exponential growth e^{rate·t}, rate [1/s].
    Unstable { rate: f64 },
}

/// Eigenpairs, ascending in ω².
#[derive(Clone, Debug, PartialEq)]
pub struct Modes {
    /// DOF indices (into q) of the flexible DOFs the modes live on.
    pub dofs: Vec<usize>,
    /// ω² [rad²/s²].
    pub eigenvalues: Vec<f64>,
    /// Mass-normalised shapes, one per mode, over `dofs`.
    pub shapes: Vec<Vec<f64>>,
    /// M0 restricted to `dofs` (row-major) for orthogonality checks.
    pub mass: Vec<f64>,
}

impl Modes {
    pub fn frequency(&self, i: usize) -> Frequency {
        let l = self.eigenvalues[i];
        if l >= 0.0 {
            Frequency::Stable(l.sqrt())
        } else {
            Frequency::Unstable { rate: (-l).sqrt() }
        }
    }
}

/// Modes at (q, q̇, q̈, t) with inputs u.
pub fn modes_at(
    mech: &Mechanism,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
    t: f64,
    u: &[f64],
) -> Result<Modes, SimError> {
    let n = mech.n_dofs();
    let mut ev = Evaluator::<f64>::new(mech);
    let mut tw = TangentWork::new(mech);
    let mut tan = Tangent::new(n);
    let mut r = vec![0.0; n];
    let inp = Inputs {
        t,
        u,
        load_scale: 1.0,
    };
    ev.residual(mech, q, qd, qdd, inp, &mut r)?;
    tangent(mech, &ev, &mut tw, q, qd, qdd, inp, &mut tan)?;
    modes_of(mech, &tan, t)
}

/// Modes at rest in the initial configuration (q = 0) under the constant
/// loads, t = 0.
pub fn modes_at_rest(mech: &Mechanism) -> Result<Modes, SimError> {
    let z = vec![0.0; mech.n_dofs()];
    let u = vec![0.0; mech.n_actuators()];
    modes_at(mech, &z, &z, &z, 0.0, &u)
}

/// Modes of a given tangent (flexible block, joints locked).
pub fn modes_of(mech: &Mechanism, tan: &Tangent, t: f64) -> Result<Modes, SimError> {
    let n = tan.n;
    let dofs: Vec<usize> = (0..n)
        .filter(|&k| mech.dofs()[k].kind == DofKind::Flexible)
        .collect();
    let m = dofs.len();
    let block = |a: &[f64]| -> Vec<f64> {
        (0..m * m)
            .map(|ij| a[dofs[ij / m] * n + dofs[ij % m]])
            .collect()
    };
    let (eigenvalues, phi) =
        symmetric_modes(&block(&tan.k), &block(&tan.m), m).map_err(|e| SimError::Singular {
            time: t,
            what: match e {
                EigenError::MassNotPositiveDefinite => {
                    "flexible mass block M0 (not positive definite: add rotary inertia?)"
                }
                EigenError::SingularFactor => "Cholesky factor",
                EigenError::NotConverged => {
                    "eigenvalue iteration (did not converge: non-finite stiffness?)"
                }
            },
        })?;
    let shapes = (0..m)
        .map(|j| (0..m).map(|i| phi[i * m + j]).collect())
        .collect();
    let mass = (0..m * m)
        .map(|ij| {
            let (a, b) = (dofs[ij / m], dofs[ij % m]);
            0.5 * (tan.m[a * n + b] + tan.m[b * n + a])
        })
        .collect();
    Ok(Modes {
        dofs,
        eigenvalues,
        shapes,
        mass,
    })
}
