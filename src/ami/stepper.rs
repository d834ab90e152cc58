//! The plant-like AMI stepper: generalised-α on the modal LTV, MDM/MAM
//! output, save/restore — shaped like [`crate::ltv::LtvInstance`] so that a
//! `PlantInstance` can wrap it. Its communication step is the plant's one
//! loop ([`crate::plant::step`]; [`AmiIntegrator`] implements its
//! sub-steps, the re-solve of z̈ at an input jump and the rollback).

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::cell::RefCell;
use std::sync::Arc;

use super::mam::MamOperator;
use super::modal::ModalTrack;
use super::reduced::{ReducedModel, ReducedSystem};
use super::{AmiConfig, AmiTables, Correction, Matrix};
use crate::engine::dense::{Lu, PivotTol};
use crate::integrator::{GenAlpha, GenAlphaState, SecondOrderSystem, StepFailure};
use crate::plant::step::{Failure, SubStepping};
use crate::plant::StepError;

/// Leading tag of a saved AMI state (format version 1).
const STATE_TAG: f64 = 1.0e6 + 5.0;

/// One AMI simulation: the modal state z = (δq_P, η), its stepper and every
/// workspace, allocated in [`AmiIntegrator::new`].
pub struct AmiIntegrator {
    tables: Arc<AmiTables>,
    /// The reduced model and the precomputed MAM operator (with
    /// `Correction::Acceleration`): immutable, shareable by instances.
    model: Arc<ReducedModel>,
    mam: Option<Arc<MamOperator>>,
    config: AmiConfig,
    stepper: GenAlpha,
    state: GenAlphaState,
    good: GenAlphaState,
    /// The state at the start of the last step, after the re-solve of z̈.
    entry: GenAlphaState,
    u: Vec<f64>,
    buf: RefCell<Vec<f64>>,
    // output workspace (n = full DOFs, r = reduced, ns = |S|)
    tb: Vec<f64>,
    tbd: Vec<f64>,
    tbdd: Vec<f64>,
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
    rv: Vec<f64>,
    mm: Vec<f64>,
    cm: Vec<f64>,
    km: Vec<f64>,
    /// The workspace of [`AmiTables::interpolate_into`] (n×n; empty when
    /// the tables hold M0, C0, K0 themselves: it is not used then).
    scratch: Vec<f64>,
    /// K_SS (|S|×|S|) and its LU.
    lu: Vec<f64>,
    kss_lu: Lu<f64>,
    rhs: Vec<f64>,
    /// The modal mass Tᵀ M T (r×r) and its LU.
    lu_r: Vec<f64>,
    mr_lu: Lu<f64>,
}

impl AmiIntegrator {
    /// The modal LTV of `tables` with `config.modes` modes of `track` (from
    /// [`AmiTables::analyse`], shared by instances of different mode counts).
    /// Errors as [`ReducedModel::build`].
    pub fn new(
        tables: Arc<AmiTables>,
        track: &ModalTrack,
        config: AmiConfig,
    ) -> Result<Self, String> {
        let model = ReducedModel::build(&tables, track, config.modes, config.frozen)?;
        Self::on_model(tables, model, config)
    }

    /// [`AmiIntegrator::new`] taking the track (its basis moves into the
    /// reduced model: [`ReducedModel::build_owned`]).
    pub fn with_track(
        tables: Arc<AmiTables>,
        track: ModalTrack,
        config: AmiConfig,
    ) -> Result<Self, String> {
        let model = ReducedModel::build_owned(&tables, track, config.modes, config.frozen)?;
        Self::on_model(tables, model, config)
    }

    /// The integrator on a reduced model: its MAM operator, workspaces.
    fn on_model(
        tables: Arc<AmiTables>,
        model: ReducedModel,
        config: AmiConfig,
    ) -> Result<Self, String> {
        let mam = match config.correction {
            Correction::Acceleration | Correction::Excitation => Some(Arc::new(
                MamOperator::build_for(&tables, &model, config.correction)?,
            )),
            Correction::Displacement => None,
        };
        Ok(Self::from_parts(tables, Arc::new(model), mam, config))
    }

    /// The immutable parts of this integrator (its reduced model and MAM
    /// operator), for [`AmiIntegrator::from_parts`].
    pub fn parts(&self) -> (Arc<ReducedModel>, Option<Arc<MamOperator>>) {
        (self.model.clone(), self.mam.clone())
    }

    /// A new integrator on the parts of one built by [`AmiIntegrator::new`]
    /// with the same `tables` and `config` (only the workspaces are new).
    pub fn from_parts(
        tables: Arc<AmiTables>,
        model: Arc<ReducedModel>,
        mam: Option<Arc<MamOperator>>,
        config: AmiConfig,
    ) -> Self {
        let (n, r, ns) = (model.n, model.r, model.modal.len());
        let m_in = tables.data.m;
        AmiIntegrator {
            stepper: GenAlpha::new(r, config.params).keep_matrices_per_time(),
            state: GenAlphaState::zeros(r),
            good: GenAlphaState::zeros(r),
            entry: GenAlphaState::zeros(r),
            u: vec![0.0; m_in],
            buf: RefCell::new(vec![0.0; n]),
            tb: vec![0.0; n * r],
            tbd: vec![0.0; n * r],
            tbdd: vec![0.0; n * r],
            q: vec![0.0; n],
            qd: vec![0.0; n],
            qdd: vec![0.0; n],
            rv: vec![0.0; n],
            mm: vec![0.0; n * n],
            cm: vec![0.0; n * n],
            km: vec![0.0; n * n],
            scratch: vec![0.0; if tables.matrices.is_some() { n * n } else { 0 }],
            lu: vec![0.0; ns * ns],
            kss_lu: Lu::new(ns),
            rhs: vec![0.0; n.max(r)],
            lu_r: vec![0.0; r * r],
            mr_lu: Lu::new(r),
            tables,
            model,
            mam,
            config,
        }
    }

    pub fn model(&self) -> &ReducedModel {
        &self.model
    }
    pub fn config(&self) -> AmiConfig {
        self.config
    }
    /// The modal state (z, ż, z̈, a at t).
    pub fn state(&self) -> &GenAlphaState {
        &self.state
    }
    pub fn time(&self) -> f64 {
        self.state.t
    }

    /// Undo the last [`Self::step`]: back to its start time, with z̈ already
    /// re-solved for its input (which stays held), so the state is
    /// consistent with the held input. No allocation.
    pub fn undo_step(&mut self) {
        self.state.copy_from(&self.entry);
        self.good.copy_from(&self.entry);
    }

    /// Hold `u` as the input the current state was integrated with, without
    /// re-solving z̈ (after [`Self::restore_state`]: the next
    /// [`Self::step`] then re-solves z̈ exactly when its input differs, as the
    /// original run did). Error: wrong length or a non-finite entry.
    pub fn hold(&mut self, u: &[f64]) -> Result<(), String> {
        self.read_inputs(u)
    }

    fn read_inputs(&mut self, u: &[f64]) -> Result<(), String> {
        if u.len() != self.u.len() {
            return Err(format!("expected {} inputs, got {}", self.u.len(), u.len()));
        }
        if let Some(i) = u.iter().position(|v| !v.is_finite()) {
            return Err(format!("input u[{i}] = {} is not finite", u[i]));
        }
        self.u.copy_from_slice(u);
        Ok(())
    }

    /// Start at `t0` with input `u`: z0, ż0 are the M0-orthogonal
    /// projections of the tables' q0, q̇0 onto the basis,
    /// (TᵀM0T) z0 = TᵀM0 q0, (TᵀM0T) ż0 = TᵀM0 (q̇0 − Ṫ z0) (exact if q0, q̇0
    /// lie in the span), then the consistent z̈0.
    pub fn initialize(&mut self, t0: f64, u: &[f64]) -> Result<(), String> {
        self.read_inputs(u)?;
        self.stepper.reset_cache();
        let d = self.tables.data.clone();
        let (n, r) = (self.model.n, self.model.r);
        let at = d.locate(t0);
        self.model
            .basis_into(at, &mut self.tb, &mut self.tbd, &mut self.tbdd);
        self.tables.mass_interpolated(at, &mut self.mm);
        // lu_r = Tᵀ M T
        for i in 0..r {
            for j in 0..r {
                let mut s = 0.0;
                for a in 0..n {
                    for b in 0..n {
                        s += self.tb[a * r + i] * self.mm[a * n + b] * self.tb[b * r + j];
                    }
                }
                self.lu_r[i * r + j] = s;
            }
        }
        self.mr_lu
            .factor_with(&self.lu_r, PivotTol::Absolute(0.0))
            .map_err(|_| format!("AMI: singular modal mass at t = {t0} s"))?;
        let project = |tb: &[f64], mm: &[f64], v: &[f64], out: &mut [f64]| {
            for i in 0..r {
                out[i] = (0..n)
                    .map(|a| tb[a * r + i] * (0..n).map(|b| mm[a * n + b] * v[b]).sum::<f64>())
                    .sum();
            }
        };
        project(&self.tb, &self.mm, &d.q0, &mut self.rhs[..r]);
        self.mr_lu.solve(&mut self.rhs[..r]);
        self.state.q.copy_from_slice(&self.rhs[..r]);
        for a in 0..n {
            self.qd[a] = d.qd0[a]
                - (0..r)
                    .map(|i| self.tbd[a * r + i] * self.state.q[i])
                    .sum::<f64>();
        }
        project(&self.tb, &self.mm, &self.qd, &mut self.rhs[..r]);
        self.mr_lu.solve(&mut self.rhs[..r]);
        self.state.qd.copy_from_slice(&self.rhs[..r]);
        self.state.t = t0;
        self.accelerate_start(t0)
    }

    /// Start at rest in the static equilibrium at `t0`
    /// ([`crate::perturbation::statics`]): δq0 = T z0 with the Galerkin
    /// static problem (TᵀK0T)(t0) z0 = Tᵀ r(t0) for the input u = 0 (its
    /// neutral coordinates held at 0) with the full DOFs k with `hold[k]`
    /// (length n) held: the reconstructed δq_k = 0, i.e. (T z0)_k = 0, and
    /// with [`Correction::Excitation`] on a modal DOF k the row k of its
    /// output, (A_z z0)_k + (C̃ (s + load))_k = 0 ([`MamOperator`]), so that
    /// the held joints show δe = 0 while the correction keeps its joint rows
    /// (module doc of [`super::mam`]); solved in the null space of these
    /// constraints ([`crate::engine::statics::constrained_static`]). Then
    /// δq̇0 = T ż0 + Ṫ z0 = 0 in the M0 norm,
    /// (TᵀM0T) ż0 = −TᵀM0Ṫ z0, then the consistent z̈0 for the held input
    /// `u`. At rest the physical δq, not z, is static: the reduced K̂ also
    /// holds TᵀC0Ṫ + TᵀM0T̈, which do not vanish at t0 when K0 depends on
    /// the nominal acceleration (N0, G0 through σ0: Φ̈(t0) ≠ 0 while the
    /// motion starts from rest), and K̂ z0 = σ̂ would put δq̈0 = T̈ z0 ≠ 0 (the
    /// spatial arm: 0.15 mrad of base yaw at t0 by symmetry breaking; the
    /// basis rates of K̂ are finite differences on the grid, not zero there).
    /// With every mode this is exactly the full model's static start. Allocates
    /// (set-up only).
    pub fn initialize_static(&mut self, t0: f64, u: &[f64], hold: &[bool]) -> Result<(), String> {
        self.read_inputs(u)?;
        self.stepper.reset_cache();
        let (n, r) = (self.model.n, self.model.r);
        let zero_u = vec![0.0; self.u.len()];
        let sys = ReducedSystem {
            tables: &self.tables,
            model: &self.model,
            u: &zero_u,
            buf: &self.buf,
        };
        let f = sys.dense_at(t0).f;
        let d = self.tables.data.clone();
        let at = d.locate(t0);
        self.model
            .basis_into(at, &mut self.tb, &mut self.tbd, &mut self.tbdd);
        let tb = &self.tables;
        tb.mass_interpolated(at, &mut self.mm);
        tb.interpolate_into(Matrix::Stiffness, at, &mut self.km, &mut self.scratch);
        // Tᵀ A B for row-major n×n A and n×r B into an r×r row-major matrix
        let project = |a: &[f64], b: &[f64], tb: &[f64]| {
            let mut ab = vec![0.0; n * r];
            for i in 0..n {
                for k in 0..n {
                    let aik = a[i * n + k];
                    if aik != 0.0 {
                        for j in 0..r {
                            ab[i * r + j] += aik * b[k * r + j];
                        }
                    }
                }
            }
            let mut out = vec![0.0; r * r];
            for i in 0..r {
                for j in 0..r {
                    out[i * r + j] = (0..n).map(|a| tb[a * r + i] * ab[a * r + j]).sum();
                }
            }
            out
        };
        let kr = project(&self.km, &self.tb, &self.tb);
        // the held DOFs k: the reconstructed δq_k = 0; with the excitation
        // correction on a modal k its row of δq_S = A_z z + C̃ (s + load)_S
        // ([`MamOperator`]), else (T z)_k = 0
        let exc = match (&self.mam, self.config.correction) {
            (Some(op), Correction::Excitation) => Some(op.clone()),
            _ => None,
        };
        let mut offset = vec![0.0; self.model.modal.len()];
        if let Some(op) = &exc {
            let load = self.tables.load.as_ref().map(|l| {
                l(t0, &mut self.rv);
                &self.rv[..]
            });
            let zeros = vec![0.0; r];
            op.apply(
                at,
                &self.model.modal,
                &zeros,
                &zeros,
                &zeros,
                &zero_u,
                load,
                &mut offset,
            );
        }
        let (mut c, mut held_value) = (Vec::new(), Vec::new());
        for (k, _) in hold.iter().enumerate().filter(|(_, &h)| h) {
            match (&exc, self.model.modal.binary_search(&k)) {
                (Some(op), Ok(i)) => {
                    c.extend((0..r).map(|j| op.state_map.value(at, i * op.state_cols + j)));
                    held_value.push(-offset[i]);
                }
                _ => {
                    c.extend_from_slice(&self.tb[k * r..(k + 1) * r]);
                    held_value.push(0.0);
                }
            }
        }
        let z = crate::engine::statics::constrained_static(&kr, r, &f, &c, &held_value)
            .map_err(|e| format!("AMI static start at t = {t0} s: {e}"))?;
        let mr = project(&self.mm, &self.tb, &self.tb);
        let mtd = project(&self.mm, &self.tbd, &self.tb);
        let mut zd: Vec<f64> = (0..r)
            .map(|i| -(0..r).map(|j| mtd[i * r + j] * z[j]).sum::<f64>())
            .collect();
        self.lu_r.copy_from_slice(&mr);
        self.mr_lu
            .factor_with(&self.lu_r, PivotTol::Absolute(0.0))
            .map_err(|_| format!("AMI: singular modal mass at t = {t0} s"))?;
        self.mr_lu.solve(&mut zd);
        self.state = GenAlphaState::zeros(r);
        self.state.q.copy_from_slice(&z);
        self.state.qd.copy_from_slice(&zd);
        self.state.t = t0;
        self.accelerate_start(t0)
    }

    /// The consistent z̈ at t0 of the state set by an initialisation.
    fn accelerate_start(&mut self, t0: f64) -> Result<(), String> {
        let sys = ReducedSystem {
            tables: &self.tables,
            model: &self.model,
            u: &self.u,
            buf: &self.buf,
        };
        self.stepper
            .initialize(&sys, &mut self.state)
            .map_err(|e| format!("AMI initialization: {e}"))?;
        if !self.state.is_finite() {
            return Err(format!(
                "AMI initialization: non-finite initial acceleration at t = {t0} s"
            ));
        }
        self.good.copy_from(&self.state);
        Ok(())
    }

    /// Integrate from `t` to exactly `t + h` in ceil(h/max_step) equal
    /// sub-steps with the input `u` held (z̈ first re-solved for `u` at t if
    /// it differs from the held one), through the plant's one
    /// communication-step loop ([`crate::plant::step`]). No allocation. On
    /// bad input nothing is integrated ([`StepError::Input`],
    /// [`crate::plant::substep_plan`]); on a singular or non-finite sub-step
    /// the state is rolled back to the last good sub-step
    /// ([`StepError::Diverged`] at its time).
    pub fn step(&mut self, t: f64, h: f64, max_step: f64, u: &[f64]) -> Result<(), StepError> {
        let plan = crate::plant::substep_plan(t, h, max_step)?;
        self.step_planned(t, h, plan, u)
    }

    /// [`Self::step`] with its sub-step plan `(n_sub, h_sub [s])` from
    /// [`crate::plant::substep_plan`] for (t, h) already made (the caller
    /// checked t, h and `maxStep`). No allocation.
    pub fn step_planned(
        &mut self,
        t: f64,
        h: f64,
        plan: (usize, f64),
        u: &[f64],
    ) -> Result<(), StepError> {
        let jump = u != self.u;
        self.read_inputs(u).map_err(StepError::Input)?;
        self.state.t = t;
        crate::plant::step::communication_step(self, t, h, plan, jump)
    }

    /// MDM δq, δq̇, δq̈ at the state's time into the workspace.
    fn mdm(&mut self) {
        let (n, r) = (self.model.n, self.model.r);
        let at = self.tables.data.locate(self.state.t);
        self.model
            .basis_into(at, &mut self.tb, &mut self.tbd, &mut self.tbdd);
        let s = &self.state;
        for a in 0..n {
            let (mut q, mut qd, mut qdd) = (0.0, 0.0, 0.0);
            for i in 0..r {
                let (t0, t1, t2) = (
                    self.tb[a * r + i],
                    self.tbd[a * r + i],
                    self.tbdd[a * r + i],
                );
                q += t0 * s.q[i];
                qd += t0 * s.qd[i] + t1 * s.q[i];
                qdd += t0 * s.qdd[i] + 2.0 * t1 * s.qd[i] + t2 * s.q[i];
            }
            self.q[a] = q;
            self.qd[a] = qd;
            self.qdd[a] = qdd;
        }
    }

    /// δq at the state's time by the configured [`Correction`] into `out`
    /// (length n). No allocation; MAM costs one |S|×|S| LU.
    pub fn delta_q(&mut self, out: &mut [f64]) -> Result<(), String> {
        match self.config.correction {
            Correction::Displacement => {
                self.mdm();
                out.copy_from_slice(&self.q);
                Ok(())
            }
            Correction::Acceleration | Correction::Excitation => {
                self.mdm();
                out.copy_from_slice(&self.q);
                let Some(op) = &self.mam else {
                    return self.delta_q_mam(out);
                };
                let t = self.state.t;
                let at = self.tables.data.locate(t);
                let load = match &self.tables.load {
                    Some(f) => {
                        f(t, &mut self.rv);
                        Some(&self.rv[..])
                    }
                    None => None,
                };
                let s = &self.state;
                op.apply(
                    at,
                    &self.model.modal,
                    &s.q,
                    &s.qd,
                    &s.qdd,
                    &self.u,
                    load,
                    &mut self.rhs,
                );
                for (i, &a) in self.model.modal.iter().enumerate() {
                    out[a] = self.rhs[i];
                }
                Ok(())
            }
        }
    }

    /// The MDM δq̇, δq̈ computed by the last [`AmiIntegrator::delta_q`]
    /// (or [`AmiIntegrator::delta_qd`]) call, at the state's time then.
    pub fn mdm_rates(&self) -> (&[f64], &[f64]) {
        (&self.qd, &self.qdd)
    }

    /// MDM δq̇ = T ż + Ṫ z into `out` (length n).
    pub fn delta_qd(&mut self, out: &mut [f64]) {
        self.mdm();
        out.copy_from_slice(&self.qd);
    }

    /// MAM (slide 14) on the modal partition S, evaluated directly (one LU of
    /// the interpolated K0,SS; the reference for the precomputed
    /// [`MamOperator`] that [`AmiIntegrator::delta_q`] uses):
    /// δq_S = K0,SS⁻¹ (r_S − (M0 δq̈ + C0 δq̇)_S − K0,SP δq_P) with the MDM
    /// δq, δq̇, δq̈ and r(t) at the state's time; δq_P = z_P. Error if K0,SS
    /// is singular.
    pub fn delta_q_mam(&mut self, out: &mut [f64]) -> Result<(), String> {
        self.mdm();
        let t = self.state.t;
        let d = self.tables.data.clone();
        let n = d.n;
        let at = d.locate(t);
        let tb = &self.tables;
        tb.mass_interpolated(at, &mut self.mm);
        tb.interpolate_into(Matrix::Damping, at, &mut self.cm, &mut self.scratch);
        tb.interpolate_into(Matrix::Stiffness, at, &mut self.km, &mut self.scratch);
        self.tables.load_into(t, &self.u, &mut self.rv);
        out.copy_from_slice(&self.q);
        let (modal, phys) = (&self.model.modal, &self.model.phys);
        let ns = modal.len();
        for (i, &a) in modal.iter().enumerate() {
            let mut v = self.rv[a];
            for b in 0..n {
                v -= self.mm[a * n + b] * self.qdd[b] + self.cm[a * n + b] * self.qd[b];
            }
            for &p in phys {
                v -= self.km[a * n + p] * self.q[p];
            }
            self.rhs[i] = v;
            for (j, &b) in modal.iter().enumerate() {
                self.lu[i * ns + j] = self.km[a * n + b];
            }
        }
        solve_kss(&self.lu, &mut self.kss_lu, &mut self.rhs, ns, t)?;
        for (i, &a) in modal.iter().enumerate() {
            out[a] = self.rhs[i];
        }
        Ok(())
    }

    /// The standard static-correction form, for comparison with MAM:
    /// δq_S = (Φη)_S + (K0,SS⁻¹ − Φ Λ⁻¹ Φᵀ)(r_S − K0,SP δq_P), δq_P = z_P,
    /// Λ = diag(ω²) of the kept modes, Φ, Λ interpolated at t. Equal to MAM
    /// for a time-invariant, symmetric system with modal (e.g. Rayleigh)
    /// damping and S = all DOFs; otherwise an approximation of it.
    pub fn delta_q_static_correction(&mut self, out: &mut [f64]) -> Result<(), String> {
        self.mdm();
        let t = self.state.t;
        let d = self.tables.data.clone();
        let n = d.n;
        let at = d.locate(t);
        self.tables
            .interpolate_into(Matrix::Stiffness, at, &mut self.km, &mut self.scratch);
        self.tables.load_into(t, &self.u, &mut self.rv);
        let (modal, phys) = (&self.model.modal, &self.model.phys);
        let (ns, np, r) = (modal.len(), phys.len(), self.model.r);
        for (i, &a) in modal.iter().enumerate() {
            let mut v = self.rv[a];
            for &p in phys {
                v -= self.km[a * n + p] * self.q[p];
            }
            self.rhs[i] = v;
            // keep the load in rv (modal rows) for the modal part
            self.rv[a] = v;
            for (j, &b) in modal.iter().enumerate() {
                self.lu[i * ns + j] = self.km[a * n + b];
            }
        }
        solve_kss(&self.lu, &mut self.kss_lu, &mut self.rhs, ns, t)?;
        out.copy_from_slice(&self.q);
        for (i, &a) in modal.iter().enumerate() {
            out[a] += self.rhs[i];
        }
        // − Φ Λ⁻¹ Φᵀ r_S
        for j in 0..self.model.modes {
            let col = np + j;
            let phit_r: f64 = modal
                .iter()
                .map(|&a| self.tb[a * r + col] * self.rv[a])
                .sum();
            let w = phit_r / self.model.omega2.value(at, j);
            for &a in modal {
                out[a] -= self.tb[a * r + col] * w;
            }
        }
        Ok(())
    }

    /// Append the dynamic state (t, z, ż, z̈, a; pointer-free) to `out`.
    pub fn save_state(&self, out: &mut Vec<f64>) {
        let s = &self.state;
        out.push(STATE_TAG);
        out.push(self.model.r as f64);
        out.push(s.t);
        out.extend_from_slice(&s.q);
        out.extend_from_slice(&s.qd);
        out.extend_from_slice(&s.qdd);
        out.extend_from_slice(&s.a);
    }

    /// Restore a state written by [`AmiIntegrator::save_state`] of an
    /// integrator with the same reduced size.
    pub fn restore_state(&mut self, state: &[f64]) -> Result<(), String> {
        let r = self.model.r;
        if state.len() != 3 + 4 * r || state[0] != STATE_TAG || state[1] != r as f64 {
            return Err(format!(
                "not a saved state of this AMI integrator (r = {r}): expected {} values starting with the AMI tag, got {}",
                3 + 4 * r,
                state.len()
            ));
        }
        let s = &mut self.state;
        s.t = state[2];
        let body = &state[3..];
        s.q.copy_from_slice(&body[..r]);
        s.qd.copy_from_slice(&body[r..2 * r]);
        s.qdd.copy_from_slice(&body[2 * r..3 * r]);
        s.a.copy_from_slice(&body[3 * r..]);
        self.good.copy_from(&self.state);
        Ok(())
    }
}

/// The modal state in the plant's communication-step loop: z̈ jumps with
/// the held input at the communication point (second-order response to a
/// zero-order-hold input, as in `LtvInstance`; an unchanged input leaves z̈
/// consistent), the start of the step is kept for
/// [`AmiIntegrator::undo_step`], a singular or non-finite sub-step is
/// refused (back to the last good sub-step).
impl SubStepping for AmiIntegrator {
    fn now(&self) -> f64 {
        self.state.t
    }

    fn reaccelerate(&mut self) -> Result<(), StepError> {
        let sys = ReducedSystem {
            tables: &self.tables,
            model: &self.model,
            u: &self.u,
            buf: &self.buf,
        };
        self.stepper
            .reaccelerate(&sys, &mut self.state)
            .map_err(|e| StepError::Diverged {
                time: self.state.t,
                message: format!("re-solving the modal accelerations for the new inputs: {e}"),
            })
    }

    fn keep_start(&mut self) {
        self.entry.copy_from(&self.state);
    }

    fn keep_good(&mut self) {
        self.good.copy_from(&self.state);
    }

    fn advance(&mut self, h: f64, t_next: f64) -> Result<(), Failure> {
        let sys = ReducedSystem {
            tables: &self.tables,
            model: &self.model,
            u: &self.u,
            buf: &self.buf,
        };
        match self.stepper.step_h(&sys, &mut self.state, h, t_next) {
            Err(StepFailure::Singular { time }) => Err(Failure::Refused(format!(
                "singular modal iteration matrix at t = {time} s"
            ))),
            Err(e) => Err(Failure::Refused(e.to_string())),
            Ok(()) if !self.state.is_finite() => Err(Failure::Refused(format!(
                "modal state became non-finite in the sub-step to t = {t_next} s"
            ))),
            Ok(()) => Ok(()),
        }
    }

    fn roll_back(&mut self, _t_next: f64, why: String) -> String {
        self.state.copy_from(&self.good);
        why
    }
}

/// Solve K_SS x = rhs[..ns] in place with the |S|×|S| matrix `k` and the
/// LU workspace `lu` (relative pivot threshold ns·ε·max|K|). No allocation.
fn solve_kss(
    k: &[f64],
    lu: &mut Lu<f64>,
    rhs: &mut [f64],
    ns: usize,
    t: f64,
) -> Result<(), String> {
    let scale = k.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
    lu.factor_with(k, PivotTol::Absolute(scale * ns as f64 * f64::EPSILON))
        .map_err(|_| {
            format!("AMI mode acceleration: K0 on the modal DOFs is singular at t = {t} s")
        })?;
    lu.solve(&mut rhs[..ns]);
    Ok(())
}

/// The sizes that set the arithmetic of one AMI communication step
/// ([`step_flops`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StepSize {
    /// Reduced coordinates r.
    pub r: usize,
    /// Inputs m of the modal LTV (B̂ is r × m).
    pub inputs: usize,
    /// Held inputs that are not zero (the others are skipped).
    pub held_nonzero: usize,
    /// Output rows formed from the modal state (mechanism FMU: one per
    /// joint and 3 per output point and joint node).
    pub rows: usize,
    /// The entries of x = (z, ż, z̈, u, 1) the output map stores and whose
    /// held values are not zero: the columns the output rows visit (rows
    /// that read δq only: r + 1 for the excitation correction, z and the
    /// excitation; 3r + the nonzero held inputs + 1 for MAM; r for MDM).
    pub output_columns: usize,
    /// Full DOFs n (the validity bounds).
    pub n: usize,
}

/// Floating-point operations of one AMI communication step, by part.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StepFlops {
    /// M̂, Ĉ, K̂ interpolated once (kept for the re-solve at the next
    /// communication point).
    pub matrices: usize,
    /// ŝ + B̂ u at t and at t + h.
    pub force: usize,
    /// The re-solve of z̈ for the new input: f − Ĉż − K̂z, LU of M̂, solve,
    /// the shift of a.
    pub resolve: usize,
    /// The generalised-α step: predictor, right-hand side, S = M̂ + c_γ Ĉ +
    /// c_β K̂, its LU, solve, corrector.
    pub step: usize,
    /// The output rows from x = (z, ż, z̈, u, 1) through the tabulated map
    /// (quadratic in the interpolation weight).
    pub outputs: usize,
    /// The sufficient test against the validity bounds (block norms of x,
    /// Σ_B ρ_a,B ‖x_B‖ per DOF).
    pub bound: usize,
}

impl StepFlops {
    pub fn total(&self) -> usize {
        self.matrices + self.force + self.resolve + self.step + self.outputs + self.bound
    }
}

/// The flops of one AMI communication step as implemented (one sub-step,
/// `maxStep` ≥ h; a new held input, as in a closed loop: z̈ re-solved), counted
/// from the algorithm: +, −, ×, ÷, √ one each, an interpolated table entry
/// 3 (b − a, w·, +), an r × r LU with partial pivoting Σ_k [(r−k−1) ÷ +
/// 2 (r−k−1)²], its solve 2r² + r, a dot product of length l 2l. Not
/// counted: the exact `Mee`/`u0` (rigid-body Newton–Euler) and the
/// absolute positions of the mechanism FMU's outputs, and every
/// comparison, copy and index.
pub fn step_flops(s: StepSize) -> StepFlops {
    let StepSize {
        r,
        inputs,
        held_nonzero: nu,
        rows,
        output_columns,
        n,
    } = s;
    let lu = r * r.saturating_sub(1) / 2 + r.saturating_sub(1) * r * (2 * r).saturating_sub(1) / 3;
    let solve = 2 * r * r + r;
    // f − C v − K q: two dot products of length r and two subtractions per row
    let rhs = r * (4 * r + 2);
    let nx = 3 * r + inputs + 1;
    StepFlops {
        matrices: 3 * r * r * 3,
        force: 2 * (3 * r + nu * r * 5),
        resolve: rhs + lu + solve + 2 * r,
        step: 14 * r + rhs + 4 * r * r + lu + solve + 6 * r,
        outputs: 6 * rows * output_columns,
        bound: 2 * nx + 5 + 10 * n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_flops_lu_and_solve_closed_forms_equal_a_count_of_their_loops() {
        for r in 1..=16 {
            // Lu (dense) factor: per column k and row below it one division and a
            // multiply-subtract per column to the right
            let mut lu = 0;
            for k in 0..r {
                for _ in k + 1..r {
                    lu += 1 + 2 * (r - k - 1);
                }
            }
            // Lu solve: forward dot of i terms and a subtraction, backward
            // dot of r − 1 − i terms, a subtraction and a division
            let solve: usize = (0..r).map(|i| 2 * i + 1 + 2 * (r - 1 - i) + 2).sum();
            let f = step_flops(StepSize {
                r,
                inputs: 3,
                held_nonzero: 1,
                rows: 2,
                output_columns: 3 * r + 2,
                n: 5,
            });
            let rhs = r * (4 * r + 2);
            assert_eq!(f.resolve, rhs + lu + solve + 2 * r, "r = {r}");
            assert_eq!(
                f.step,
                14 * r + rhs + 4 * r * r + lu + solve + 6 * r,
                "r = {r}"
            );
            // the rows see z, ż, z̈, the one non-zero input and the constant
            assert_eq!(f.outputs, 6 * 2 * (3 * r + 2), "r = {r}");
        }
    }
}
