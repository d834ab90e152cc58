//! Kinematics stage: x = F(q, e_p) and its rates.
//!
//! Every deformation has a target value: 0 (rigid), q_k (DOF), e_p(t)
//! (prescribed). The free coordinates solve D(x) = target by Newton's method
//! with the square Jacobian DD_f (DD restricted to the free coordinates),
//! starting from the previous solution. Differentiating D(x(t)) = e(t):
//! DD_f ẋ = ė, DD_f ẍ = ë − [ẋᵀ D²Dᵢ ẋ]ᵢ; hence DF = DD_f⁻¹ (columns of the
//! DOF and prescribed deformations) and D²F(ė, ė) = −DD_f⁻¹ [ẋᵀD²Dᵢẋ]ᵢ.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::fmt;

use super::dense::Lu;
use super::element::{ElementModel, MAX_COORDS, MAX_DEFS};
use super::model::{DefKind, Mechanism};
use super::scalar::Scalar;

/// Why the kinematics could not be solved.
#[derive(Clone, Debug, PartialEq)]
pub enum KinematicsError {
    /// Newton did not reach the tolerance; `element` holds the worst
    /// deformation (by name and local index).
    NoConvergence {
        time: f64,
        iterations: usize,
        residual: f64,
        element: String,
        deformation: usize,
    },
    /// DD_f is singular: the coordinate (node and component) whose pivot
    /// vanished is not determined by the deformations (a mechanism or a
    /// redundant constraint).
    Singular { time: f64, coordinate: String },
}

impl fmt::Display for KinematicsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            KinematicsError::NoConvergence {
                time,
                iterations,
                residual,
                element,
                deformation,
            } => write!(
                f,
                "kinematics at t = {time} s: Newton did not converge in {iterations} iterations \
                 (residual {residual:e}, largest in deformation {} of element `{element}`)",
                deformation + 1
            ),
            KinematicsError::Singular { time, coordinate } => write!(
                f,
                "kinematics at t = {time} s: singular constraint Jacobian; coordinate \
                 {coordinate} is not determined by the deformations (singular configuration \
                 or redundant constraint)"
            ),
        }
    }
}

impl std::error::Error for KinematicsError {}

/// Maximum Newton iterations of the position solve.
pub const MAX_ITERATIONS: usize = 30;

/// Kinematic state and workspace (allocated once per mechanism).
#[derive(Clone, Debug)]
pub struct KinematicsWork<T> {
    /// Global coordinates x, ẋ, ẍ.
    pub x: Vec<T>,
    pub xd: Vec<T>,
    pub xdd: Vec<T>,
    /// Deformations D(x) (all, global order).
    pub e: Vec<T>,
    /// DD_f: n_defs × n_free, row-major.
    pub dd: Vec<T>,
    /// LU of DD_f at the current x.
    pub lu: Lu<T>,
    /// The x at which `lu` was factored (valid if `lu_valid`): DD_f is a
    /// function of x alone ([`ElementModel::jacobian`]), so a Newton solve
    /// that starts where the last one ended has its DD_f factored already,
    /// and the factorisation is skipped (the same bits). Like the rest of
    /// the workspace it belongs to the mechanism it was made for
    /// ([`KinematicsWork::new`]): DD_f is that mechanism's.
    lu_x: Vec<T>,
    lu_valid: bool,
    rhs: Vec<T>,
    /// Newton iterations of the last position solve.
    pub iterations: usize,
    tol: f64,
}

/// Gather an element's coordinates from a global vector.
#[inline]
pub(crate) fn gather<T: Scalar>(coords: &[usize], v: &[T], out: &mut [T; MAX_COORDS]) {
    for (o, &c) in out.iter_mut().zip(coords) {
        *o = v[c];
    }
}

impl<T: Scalar> KinematicsWork<T> {
    /// At the initial configuration (deformations zero).
    pub fn new(mech: &Mechanism) -> Self {
        let nc = mech.n_coords();
        let nf = mech.n_free();
        let scale = mech.length_scale();
        KinematicsWork {
            x: mech.x0.iter().map(|&v| T::from_f64(v)).collect(),
            xd: vec![T::zero(); nc],
            xdd: vec![T::zero(); nc],
            e: vec![T::zero(); nf],
            dd: vec![T::zero(); nf * nf],
            lu: Lu::structured(nf, mech.kinematic_ordering()),
            lu_x: vec![T::zero(); nc],
            lu_valid: false,
            rhs: vec![T::zero(); nf],
            iterations: 0,
            tol: 1e-12 * scale,
        }
    }

    /// Absolute tolerance on |D(x) − target| [m or rad].
    pub fn tolerance(&self) -> f64 {
        self.tol
    }

    /// Evaluate e = D(x) and DD_f at the current x, every multi-turn angle
    /// on the branch nearest its value in `reference` (all deformations;
    /// the Newton targets: see [`ElementModel::deformations_near`]).
    pub fn assemble(&mut self, mech: &Mechanism, reference: &[T]) {
        let nf = mech.n_free();
        if self.lu.is_banded() {
            // only the element blocks are ever written: zero just those
            for el in &mech.elements {
                for i in 0..el.kind.n_defs() {
                    let row = (el.def_start + i) * nf;
                    for &c in &el.coords {
                        if let Some(j) = mech.free_of[c] {
                            self.dd[row + j] = T::zero();
                        }
                    }
                }
            }
        } else {
            self.dd.fill(T::zero());
        }
        let mut xe = [T::zero(); MAX_COORDS];
        let mut de = [T::zero(); MAX_DEFS * MAX_COORDS];
        for el in &mech.elements {
            let nd = el.kind.n_defs();
            let ncl = el.kind.n_coords();
            gather(&el.coords, &self.x, &mut xe);
            let r = el.def_start..el.def_start + nd;
            el.kind.deformations_and_jacobian(
                &xe[..ncl],
                &reference[r.clone()],
                &mut self.e[r],
                &mut de[..nd * ncl],
            );
            for i in 0..nd {
                let row = (el.def_start + i) * nf;
                for (a, &c) in el.coords.iter().enumerate() {
                    if let Some(j) = mech.free_of[c] {
                        self.dd[row + j] += de[i * ncl + a];
                    }
                }
            }
        }
    }

    /// Factor `dd` (assembled at the current x) into `lu`, unless `lu`
    /// already holds the factors of DD_f at this very x (every coordinate
    /// equal: factoring again would give the same bits).
    fn factor(&mut self, mech: &Mechanism, time: f64) -> Result<(), KinematicsError> {
        if self.lu_valid && self.x == self.lu_x {
            return Ok(());
        }
        self.lu_valid = false;
        self.lu.factor(&self.dd).map_err(|col| {
            let (node, name) = mech.coordinate_name(mech.free[col]);
            KinematicsError::Singular {
                time,
                coordinate: format!("{name} of node `{}`", mech.node_names[node.0]),
            }
        })?;
        self.lu_x.copy_from_slice(&self.x);
        self.lu_valid = true;
        Ok(())
    }

    /// Solve D(x) = target for the free coordinates (Newton from the current
    /// x); on return `e`, `dd` and `lu` belong to the solution. Returns the
    /// number of Newton corrections taken.
    pub fn position(
        &mut self,
        mech: &Mechanism,
        target: &[T],
        time: f64,
    ) -> Result<usize, KinematicsError> {
        let nf = mech.n_free();
        let mut it = 0;
        let mut from_converged = false;
        loop {
            self.assemble(mech, target);
            let mut worst = (0.0f64, 0usize);
            for i in 0..nf {
                self.rhs[i] = self.e[i] - target[i];
                let r = self.rhs[i].re().abs();
                if r.is_nan() || r > worst.0 {
                    worst = (if r.is_nan() { f64::INFINITY } else { r }, i);
                }
            }
            let converged = worst.0 <= self.tol;
            // Dual numbers: the last correction must start from a converged
            // value part, so its tangent is exactly DD_f⁻¹ ∂target.
            let done = converged && (T::MIN_NEWTON_STEPS == 0 || from_converged);
            if done || it >= MAX_ITERATIONS || !worst.0.is_finite() {
                if converged {
                    self.factor(mech, time)?;
                    self.iterations = it;
                    return Ok(it);
                }
                let d = &mech.defs[worst.1];
                return Err(KinematicsError::NoConvergence {
                    time,
                    iterations: it,
                    residual: worst.0,
                    element: mech.elements[d.element.0].name.clone(),
                    deformation: d.local,
                });
            }
            self.factor(mech, time)?;
            from_converged = converged;
            self.lu.solve(&mut self.rhs);
            for (i, &c) in mech.free.iter().enumerate() {
                self.x[c] -= self.rhs[i];
            }
            it += 1;
        }
    }

    /// ẋ from the deformation rates ė (all deformations); needs the LU of
    /// the current position.
    pub fn velocity(&mut self, mech: &Mechanism, edot: &[T]) {
        self.rhs.copy_from_slice(&edot[..mech.n_free()]);
        self.lu.solve(&mut self.rhs);
        for (i, &c) in mech.free.iter().enumerate() {
            self.xd[c] = self.rhs[i];
        }
    }

    /// [ẋᵀ D²Dᵢ ẋ]ᵢ for all deformations, into `out`.
    pub fn convective(&self, mech: &Mechanism, out: &mut [T]) {
        let mut xe = [T::zero(); MAX_COORDS];
        let mut ve = [T::zero(); MAX_COORDS];
        for el in &mech.elements {
            let nd = el.kind.n_defs();
            let ncl = el.kind.n_coords();
            gather(&el.coords, &self.x, &mut xe);
            gather(&el.coords, &self.xd, &mut ve);
            el.kind.directional_second(
                &xe[..ncl],
                &ve[..ncl],
                &mut out[el.def_start..el.def_start + nd],
            );
        }
    }

    /// ẍ from the deformation accelerations ë; needs `velocity` first.
    pub fn acceleration(&mut self, mech: &Mechanism, eddot: &[T]) {
        let nf = mech.n_free();
        let mut h = std::mem::take(&mut self.rhs);
        self.convective(mech, &mut h);
        for i in 0..nf {
            h[i] = eddot[i] - h[i];
        }
        self.lu.solve(&mut h);
        for (i, &c) in mech.free.iter().enumerate() {
            self.xdd[c] = h[i];
        }
        self.rhs = h;
    }

    /// Second-order Taylor predictor x ← x + ẋ dt + ½ ẍ dt² (free coords).
    pub fn predict(&mut self, mech: &Mechanism, dt: f64) {
        for &c in &mech.free {
            self.x[c] += self.xd[c] * dt + self.xdd[c] * (0.5 * dt * dt);
        }
    }
}

impl KinematicsWork<f64> {
    /// First-order transfer functions DF = ∂x/∂(q, e_p) at the current
    /// position: `n_coords × (n_dofs + n_prescribed)` row-major (DOF columns
    /// first, then prescribed; fixed-coordinate rows are zero).
    pub fn transfer(&self, mech: &Mechanism, df: &mut [f64]) {
        let nc = mech.n_coords();
        let nq = mech.n_dofs();
        let ncol = nq + mech.n_prescribed();
        df[..nc * ncol].fill(0.0);
        let mut col = vec![0.0; mech.n_free()];
        for k in 0..ncol {
            let d = if k < nq {
                mech.dofs[k].deformation
            } else {
                mech.prescribed[k - nq]
            };
            col.fill(0.0);
            col[d] = 1.0;
            self.lu.solve(&mut col);
            for (i, &c) in mech.free.iter().enumerate() {
                df[c * ncol + k] = col[i];
            }
        }
    }
}

/// The target value of every deformation from q, q̇, q̈ and the prescribed
/// motion at t: writes `e`, `ė`, `ë` (all deformations, global order).
#[allow(clippy::too_many_arguments)]
pub fn targets<T: Scalar>(
    mech: &Mechanism,
    q: &[T],
    qd: &[T],
    qdd: &[T],
    prescribed: &[[f64; 3]],
    e: &mut [T],
    ed: &mut [T],
    edd: &mut [T],
) {
    for (i, d) in mech.defs.iter().enumerate() {
        let (a, b, c) = match d.kind {
            DefKind::Rigid => (T::zero(), T::zero(), T::zero()),
            DefKind::Flexible | DefKind::Joint { .. } => {
                let k = d.dof.unwrap_or(0);
                (q[k], qd[k], qdd[k])
            }
            DefKind::Prescribed { motion } => {
                // motions are numbered in the order of `mech.prescribed`
                let v = prescribed[motion];
                (T::from_f64(v[0]), T::from_f64(v[1]), T::from_f64(v[2]))
            }
        };
        e[i] = a;
        ed[i] = b;
        edd[i] = c;
    }
}
