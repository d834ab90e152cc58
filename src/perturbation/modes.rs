//! Natural frequencies along the trajectory (slide 10):
//! det(−ω² M0_AA + K_AA) = 0 with K the symmetric part of the variant's
//! stiffness (Kεε [+ N0] [+ G0] + [Kp 0; 0 0]) and A the active DOFs: every
//! flexible DOF plus the joint DOFs that have a proportional gain Kp > 0
//! (closed-loop modes); joints without Kp are locked (constrained modes).
//!
//! A negative eigenvalue ω² < 0 is an instability at that time; it is
//! reported as such ([`Frequency::Unstable`]), never as NaN.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use crate::engine::dense::{symmetric_eigenvalues, EigenError};
use crate::engine::model::{DofKind, Mechanism};

use super::linearize::{PerturbationError, Tables};
use super::Terms;
pub use crate::engine::modes::Frequency;

/// Per DOF of `mech`: whether it is flexible (the flags of [`active_dofs`]).
pub fn flexible_flags(mech: &Mechanism) -> Vec<bool> {
    mech.dofs()
        .iter()
        .map(|d| d.kind == DofKind::Flexible)
        .collect()
}

/// The active DOF set: flexible DOFs and joints with Kp > 0.
pub fn active_dofs(flexible: &[bool], kp_dof: &[f64]) -> Vec<usize> {
    (0..flexible.len())
        .filter(|&k| flexible[k] || kp_dof[k] > 0.0)
        .collect()
}

/// Stiffness of a variant at grid point i (n×n, row-major, not symmetrised):
/// ((Kεε + N0) + G0) + diag(Kp), N0 if `terms.dynamic`, G0 if
/// `terms.geometric`, summed entry by entry in this order (Kp added on the
/// whole diagonal, also where it is 0).
pub fn variant_stiffness(tab: &Tables, i: usize, terms: Terms, kp_dof: &[f64], out: &mut [f64]) {
    let n = tab.n;
    let k = &mut out[..n * n];
    k.copy_from_slice(&tab.kee[..n * n]);
    if terms.dynamic {
        k.iter_mut().zip(tab.n0.at(i)).for_each(|(k, x)| *k += x);
    }
    if terms.geometric {
        k.iter_mut().zip(tab.g.at(i)).for_each(|(k, x)| *k += x);
    }
    for (r, &kp) in kp_dof[..n].iter().enumerate() {
        k[r * n + r] += kp;
    }
}

/// Damping of a variant at grid point i (n×n, row-major): D0 + C0, or
/// D0 + 0.0 without the velocity terms (`terms.velocity`), entry by entry.
pub fn variant_damping(tab: &Tables, i: usize, terms: Terms, out: &mut [f64]) {
    let nn = tab.n * tab.n;
    let (out, d) = (&mut out[..nn], &tab.d[..nn]);
    if terms.velocity {
        for ((o, &d), &c) in out.iter_mut().zip(d).zip(tab.c.at(i)) {
            *o = d + c;
        }
    } else {
        for (o, &d) in out.iter_mut().zip(d) {
            *o = d + 0.0;
        }
    }
}

/// Eigenvalues ω² (ascending) of (K_s, M0) on `active` at grid point i.
///
/// Contract: K_s = ½(K + Kᵀ), M_s = ½(M0 + M0ᵀ) restricted to `active`;
/// Cholesky M_s = L Lᵀ, eigenvalues of L⁻¹ K_s L⁻ᵀ. Fails if M_s is not
/// positive definite.
pub fn eigenvalues_at(
    tab: &Tables,
    i: usize,
    terms: Terms,
    kp_dof: &[f64],
    active: &[usize],
) -> Result<Vec<f64>, PerturbationError> {
    let n = tab.n;
    let mut k = vec![0.0; n * n];
    variant_stiffness(tab, i, terms, kp_dof, &mut k);
    let m = tab.m.at(i);
    let na = active.len();
    let kk: Vec<f64> = (0..na * na)
        .map(|rc| k[active[rc / na] * n + active[rc % na]])
        .collect();
    let mm: Vec<f64> = (0..na * na)
        .map(|rc| m[active[rc / na] * n + active[rc % na]])
        .collect();
    let t = tab.time(i);
    symmetric_eigenvalues(&kk, &mm, na).map_err(|e| {
        PerturbationError(match e {
            EigenError::MassNotPositiveDefinite => {
                format!("t = {t} s: the mass matrix M0 of the active DOFs is not positive definite")
            }
            EigenError::SingularFactor => format!("t = {t} s: singular Cholesky factor"),
            EigenError::NotConverged => format!("t = {t} s: {}", EigenError::NotConverged),
        })
    })
}

/// The lowest `r` eigenvalues ω² of a variant at every grid point.
#[derive(Clone, Debug, PartialEq)]
pub struct ModeTable {
    pub r: usize,
    /// ω² [rad²/s²], r per grid point, ascending.
    pub omega2: Vec<f64>,
}

impl ModeTable {
    pub fn build(
        tab: &Tables,
        terms: Terms,
        kp_dof: &[f64],
        active: &[usize],
        r: usize,
    ) -> Result<ModeTable, PerturbationError> {
        let r = r.min(active.len());
        // grid points are independent: in parallel, the same bit for bit
        let per_point = crate::parallel::map_chunks(
            tab.len(),
            crate::parallel::default_threads(),
            || (),
            |_, i| eigenvalues_at(tab, i, terms, kp_dof, active).map(|ev| ev[..r].to_vec()),
            || PerturbationError("a modal-analysis thread panicked".into()),
        )?;
        Ok(ModeTable {
            r,
            omega2: per_point.concat(),
        })
    }

    /// Extend to the (longer) tables.
    pub fn extend(
        &mut self,
        tab: &Tables,
        terms: Terms,
        kp_dof: &[f64],
        active: &[usize],
    ) -> Result<(), PerturbationError> {
        for i in self.omega2.len() / self.r.max(1)..tab.len() {
            let ev = eigenvalues_at(tab, i, terms, kp_dof, active)?;
            self.omega2.extend_from_slice(&ev[..self.r]);
        }
        Ok(())
    }

    /// ω² of mode j at grid point i.
    pub fn at(&self, i: usize, j: usize) -> f64 {
        self.omega2[i * self.r + j]
    }

    /// The first grid point (index, ω²) where the lowest eigenvalue is
    /// negative, among points 0..=upto.
    pub fn first_negative(&self, upto: usize) -> Option<(usize, f64)> {
        if self.r == 0 {
            return None;
        }
        let len = self.omega2.len() / self.r;
        (0..len.min(upto + 1))
            .map(|i| (i, self.at(i, 0)))
            .find(|(_, l)| *l < 0.0)
    }
}

/// ω² → the frequency or the instability it means.
pub fn frequency(omega2: f64) -> Frequency {
    if omega2 >= 0.0 {
        Frequency::Stable(omega2.sqrt())
    } else {
        Frequency::Unstable {
            rate: (-omega2).sqrt(),
        }
    }
}

/// ω² as one signed number [rad/s]: √ω² if stable, −√(−ω²) (minus the
/// growth rate) if unstable.
pub fn signed_frequency(omega2: f64) -> f64 {
    match frequency(omega2) {
        Frequency::Stable(w) => w,
        Frequency::Unstable { rate } => -rate,
    }
}
