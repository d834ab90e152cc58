//! The LTV perturbation model along the nominal trajectory and its outputs.
//!
//! ```text
//!   M δq̈ + C δq̇ + K δq = σεm0(t)·[internalExcitation] + σ_in + B δu_d
//!   M = M0, C = C0·[velocity] + D0, K = Kεε + N0·[dynamic] + G0·[geometric] + diag(Kp)
//! ```
//!
//! with the terms of the chosen [`Stiffening`] (flexible rows/columns of M
//! and C dropped in the quasi-static variants), matrices interpolated
//! linearly between grid points of the [`Tables`], integrated by
//! generalised-α. The three applications of slide 6 are the joint classes of
//! the scene: a prescribed joint is not a DOF (δe ≡ 0, its reaction
//! perturbation δτ is an output); an actuated joint is a DOF with the torque
//! perturbation δu = δu_d − Kp δe as input (δu_d = 0: prescribed torques;
//! Kp > 0: the proportional part of the controller inside the plant).
//!
//! Outputs at t (first order): x_P = x0_P(t) + DF_P δq; δτ_p = Rp_q̈ δq̈ +
//! Rp_q̇ δq̇ + Rp_q δq; v_P = (x_P − x_J)·n(θ0_P + e_J) as in
//! [`crate::engine::output`].

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::sync::Arc;

use crate::integrator::{DenseSystem, GenAlpha, GenAlphaParams, GenAlphaState, SecondOrderSystem};

use super::linearize::{validity_bounds, JointRole, Linearizer, PerturbationError, Tables};
use super::modes::{active_dofs, flexible_flags, ModeTable};
use super::{Stiffening, Terms};

/// The parameters of one perturbation simulation.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    pub stiffening: Stiffening,
    /// Proportional gain Kp per actuator [N m/rad] (0: not in the plant).
    pub kp: Vec<f64>,
    /// Apply σεm0(t) as internal excitation (false: it must come in through
    /// the `sigma` inputs).
    pub internal_excitation: bool,
    /// Generalised-α spectral radius ρ∞.
    pub rho_inf: f64,
    /// Number of frequencies reported (lowest first).
    pub n_omega: usize,
}

/// The LTV system at fixed inputs, as a [`SecondOrderSystem`].
struct System<'a> {
    tab: &'a Tables,
    terms: Terms,
    flexible: &'a [bool],
    kp_dof: &'a [f64],
    excitation: bool,
    /// Input forces on q (B δu_d + σ_in), held over the step.
    input: &'a [f64],
}

impl SecondOrderSystem for System<'_> {
    fn dofs(&self) -> usize {
        self.tab.n
    }

    /// M, C, K at t: the tabulated matrices interpolated entry by entry
    /// ([`super::linearize::Series::lerp_into`], `Series::lerp`'s
    /// arithmetic, the same bits), with the constant D0, Kεε and the Kp
    /// springs added in the order of the terms, as whole rows (no
    /// per-entry branches). Quasi-static variants: the flexible
    /// rows and columns of M and C are zero.
    fn matrices(&self, t: f64, m: &mut [f64], c: &mut [f64], k: &mut [f64]) {
        let tab = self.tab;
        let n = tab.n;
        let n2 = n * n;
        let (i, w) = tab.locate(t);
        let te = self.terms;
        let (m, c, k) = (&mut m[..n2], &mut c[..n2], &mut k[..n2]);
        tab.m.lerp_into(i, w, m);
        if te.velocity {
            tab.c.lerp_into(i, w, c);
            for (c, &d) in c.iter_mut().zip(&tab.d[..n2]) {
                *c += d;
            }
        } else {
            for (c, &d) in c.iter_mut().zip(&tab.d[..n2]) {
                *c = d + 0.0;
            }
        }
        k.copy_from_slice(&tab.kee[..n2]);
        if te.dynamic {
            tab.n0.lerp_add(i, w, k);
        }
        if te.geometric {
            tab.g.lerp_add(i, w, k);
        }
        for (r, &kp) in self.kp_dof[..n].iter().enumerate() {
            k[r * n + r] += kp;
        }
        if !te.flexible_dynamics {
            for r in 0..n {
                for s in 0..n {
                    if self.flexible[r] || self.flexible[s] {
                        m[r * n + s] = 0.0;
                        c[r * n + s] = 0.0;
                    }
                }
            }
        }
    }

    fn force(&self, t: f64, f: &mut [f64]) {
        let (i, w) = self.tab.locate(t);
        for (k, fk) in f.iter_mut().enumerate() {
            let s = if self.excitation {
                self.tab.sigma.lerp(i, w, k)
            } else {
                0.0
            };
            *fk = s + self.input[k];
        }
    }
}

/// The outputs of one point P ([`crate::engine::output::OutputGeometry`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PointOutput {
    /// Absolute position r_P [m].
    pub r: [f64; 3],
    /// Deviation from the nominal rigid position [m].
    pub dr: [f64; 3],
    /// Transverse deflection in the frame of the first joint [m].
    pub v: f64,
}

impl PointOutput {
    /// The planar FMU outputs (x, y, dx, dy, v).
    pub fn planar(&self) -> [f64; 5] {
        [self.r[0], self.r[1], self.dr[0], self.dr[1], self.v]
    }
}

/// Outputs of one sample (both fidelities write the same record).
#[derive(Clone, Debug, PartialEq)]
pub struct Outputs {
    /// Per joint column (scene order): e [rad], τ [N m], δe [rad], δτ [N m].
    pub e: Vec<f64>,
    pub tau: Vec<f64>,
    pub de: Vec<f64>,
    pub dtau: Vec<f64>,
    /// Per output point: position, deviation from the nominal, transverse
    /// deflection.
    pub points: Vec<PointOutput>,
    /// Lowest frequencies (signed: negative = growth rate of an instability)
    /// [rad/s].
    pub omega: Vec<f64>,
}

impl Outputs {
    pub fn new(n_joints: usize, n_points: usize, n_omega: usize) -> Outputs {
        Outputs {
            e: vec![0.0; n_joints],
            tau: vec![0.0; n_joints],
            de: vec![0.0; n_joints],
            dtau: vec![0.0; n_joints],
            points: vec![PointOutput::default(); n_points],
            omega: vec![0.0; n_omega],
        }
    }

    /// The CSV row of [`crate::engine::output::Probe`]'s columns: time,
    /// (e, tau) per joint, (x, y, v) per point, (x, y, z, v) where
    /// `has_z` (see [`crate::engine::output::z_columns`]).
    pub fn csv_row(&self, t: f64, has_z: &[bool], row: &mut Vec<f64>) {
        row.clear();
        row.push(t);
        for (e, tau) in self.e.iter().zip(&self.tau) {
            row.push(*e);
            row.push(*tau);
        }
        for (p, &z) in self.points.iter().zip(has_z) {
            if z {
                row.extend_from_slice(&[p.r[0], p.r[1], p.r[2], p.v]);
            } else {
                row.extend_from_slice(&[p.r[0], p.r[1], p.v]);
            }
        }
    }
}

/// Why a perturbation step failed.
#[derive(Clone, Debug, PartialEq)]
pub struct Diverged {
    /// Last good time [s].
    pub time: f64,
    pub message: String,
}

/// One perturbation simulation: tables, variant, state (allocated up front;
/// [`Perturbation::step`] allocates nothing unless the tables must be
/// extended beyond their end).
pub struct Perturbation {
    pub lin: Linearizer,
    /// The tables and the frequency table, shareable between simulations
    /// (copied on write when [`Perturbation::cover`] extends them).
    pub tab: Arc<Tables>,
    pub modes: Arc<ModeTable>,
    cfg: Config,
    terms: Terms,
    flexible: Vec<bool>,
    kp_dof: Vec<f64>,
    active: Vec<usize>,
    bounds: Vec<f64>,
    /// The parameter `maxDeviation` [1]: the bounds are `bound_scale`
    /// times [`validity_bounds`].
    bound_scale: f64,
    dof_names: Vec<String>,
    stepper: GenAlpha,
    pub state: GenAlphaState,
    good: GenAlphaState,
    input: Vec<f64>,
    /// Held inputs δu_d per actuator.
    du: Vec<f64>,
    /// The values of the output rows ([`Perturbation::output_row_count`]),
    /// written by [`Perturbation::sample`] (sized here, so sampling never
    /// allocates).
    rows: Vec<f64>,
}

impl Perturbation {
    /// A simulation of the tabulated linearisation with `cfg`, at rest
    /// (δq = 0) at the first grid time.
    pub fn new(
        lin: Linearizer,
        tab: impl Into<Arc<Tables>>,
        cfg: Config,
    ) -> Result<Perturbation, PerturbationError> {
        Self::with_modes(lin, tab.into(), cfg, None)
    }

    /// As [`Perturbation::new`] with the frequency table `modes` if given
    /// (contract: built by [`ModeTable::build`] from the same `tab` and the
    /// stiffening, Kp and n_omega of `cfg`; shared, not recomputed).
    pub fn with_modes(
        lin: Linearizer,
        tab: Arc<Tables>,
        cfg: Config,
        modes: Option<Arc<ModeTable>>,
    ) -> Result<Perturbation, PerturbationError> {
        let mech = lin.mech.clone();
        let n = mech.n_dofs();
        let flexible = flexible_flags(&mech);
        if cfg.kp.len() != mech.n_actuators() {
            return Err(PerturbationError(format!(
                "{} gains Kp given (expected one per actuator: {})",
                cfg.kp.len(),
                mech.n_actuators()
            )));
        }
        let mut kp_dof = vec![0.0; n];
        for (a, &k) in mech.actuated_joints().iter().enumerate() {
            kp_dof[k] = cfg.kp[a];
        }
        let params = GenAlphaParams::from_rho_inf(cfg.rho_inf).map_err(PerturbationError)?;
        let terms = cfg.stiffening.terms();
        let active = active_dofs(&flexible, &kp_dof);
        let modes = match modes {
            Some(m) => m,
            None => Arc::new(ModeTable::build(
                &tab,
                terms,
                &kp_dof,
                &active,
                cfg.n_omega,
            )?),
        };
        let mut p = Perturbation {
            bounds: validity_bounds(&mech),
            bound_scale: 1.0,
            dof_names: mech.dofs().iter().map(|d| d.name.clone()).collect(),
            stepper: GenAlpha::new(n, params).keep_matrices_per_time(),
            state: GenAlphaState::zeros(n),
            good: GenAlphaState::zeros(n),
            input: vec![0.0; n],
            du: vec![0.0; mech.n_actuators()],
            rows: Vec::new(),
            lin,
            tab,
            modes,
            cfg,
            terms,
            flexible,
            kp_dof,
            active,
        };
        p.rows = vec![0.0; p.output_row_count()];
        let t0 = p.tab.t0;
        p.reset(t0)?;
        Ok(p)
    }

    /// Give back the linearizer and tables (to rebuild with another config).
    pub fn into_parts(self) -> (Linearizer, Arc<Tables>) {
        (self.lin, self.tab)
    }

    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Number of flexible DOFs (the `sigma` inputs).
    pub fn n_flexible(&self) -> usize {
        self.flexible.iter().filter(|f| **f).count()
    }

    /// The stepper, the state and the system with the held inputs, borrowed
    /// together.
    fn parts(&mut self) -> (&mut GenAlpha, &mut GenAlphaState, System<'_>) {
        let sys = System {
            tab: &self.tab,
            terms: self.terms,
            flexible: &self.flexible,
            kp_dof: &self.kp_dof,
            excitation: self.cfg.internal_excitation,
            input: &self.input,
        };
        (&mut self.stepper, &mut self.state, sys)
    }

    /// The static deflection at t0 if the static start applies there
    /// ([`super::statics`]): K(t0) δq_s = σεm0(t0) (if `internalExcitation`)
    /// with this variant's stiffness, K = Kεε + N0·[dynamic] +
    /// G0·[geometric] + diag(Kp), δu = σ_in = 0, the neutral DOFs and (for
    /// `start = "static"`) the actuated joint DOFs held at 0;
    /// None if it does not apply. Allocates (set-up only).
    pub fn static_deflection(&mut self, t0: f64) -> Result<Option<Vec<f64>>, PerturbationError> {
        if !super::statics::applies(self.lin.start, &self.lin.mech, &self.lin.nominal, t0) {
            return Ok(None);
        }
        let n = self.tab.n;
        let input = self.input.clone();
        let mut d = self.parts().2.dense_at(t0);
        // the load without the held inputs
        for (f, i) in d.f.iter_mut().zip(&input) {
            *f -= i;
        }
        let hold = super::statics::held_joints(self.lin.start, &self.lin.nominal, n);
        crate::engine::statics::linear_static(&d.k, n, &d.f, &hold)
            .map(Some)
            .map_err(|e| PerturbationError(format!("static start at t = {t0} s: {e}")))
    }

    /// δq̇ = 0 and δq = 0 at t0 (the static deflection of
    /// [`Perturbation::static_deflection`] where the static start applies),
    /// consistent accelerations (for the quasi-static variants: q̈ = 0 on
    /// flexible DOFs and M0ee q̈e = f_e − K_e δq on the joints).
    pub fn reset(&mut self, t0: f64) -> Result<(), PerturbationError> {
        self.state = GenAlphaState::zeros(self.tab.n);
        self.state.t = t0;
        if let Some(dq) = self.static_deflection(t0)? {
            self.state.q.copy_from_slice(&dq);
        }
        self.stepper.reset_cache();
        let (stepper, state, sys) = self.parts();
        if sys.terms.flexible_dynamics {
            stepper
                .initialize(&sys, state)
                .map_err(|e| PerturbationError(format!("initialisation: {e}")))?;
        } else {
            // joint block only (flexible rows are algebraic)
            let n = sys.tab.n;
            let joints: Vec<usize> = (0..n).filter(|&k| !sys.flexible[k]).collect();
            let nj = joints.len();
            if nj > 0 {
                let DenseSystem { m, k, f, .. } = sys.dense_at(t0);
                let mut a = vec![0.0; nj * nj];
                let mut b = vec![0.0; nj];
                for (r, &i) in joints.iter().enumerate() {
                    b[r] = f[i] - (0..n).map(|j| k[i * n + j] * state.q[j]).sum::<f64>();
                    for (s, &j) in joints.iter().enumerate() {
                        a[r * nj + s] = m[i * n + j];
                    }
                }
                let mut lu = crate::engine::dense::Lu::new(nj);
                lu.factor_with(&a, crate::engine::dense::PivotTol::Absolute(0.0))
                    .map_err(|_| {
                        PerturbationError(format!(
                            "initialisation: singular joint mass at t = {t0} s"
                        ))
                    })?;
                lu.solve(&mut b);
                for (r, &i) in joints.iter().enumerate() {
                    state.qdd[i] = b[r];
                    state.a[i] = b[r];
                }
            }
        }
        self.good.copy_from(&self.state);
        Ok(())
    }

    /// Hold inputs: δu_d per actuator [N m], σ_in per flexible DOF.
    pub fn set_inputs(&mut self, du: &[f64], sigma: &[f64]) {
        self.input.fill(0.0);
        self.du.copy_from_slice(du);
        for (a, &k) in self.lin.mech.actuated_joints().iter().enumerate() {
            self.input[k] += du[a];
        }
        let mut j = 0;
        for k in 0..self.tab.n {
            if self.flexible[k] {
                self.input[k] += sigma.get(j).copied().unwrap_or(0.0);
                j += 1;
            }
        }
    }

    /// Number of actuators (the `du` inputs).
    pub fn du_len(&self) -> usize {
        self.du.len()
    }

    /// Hold δu_d (per actuator) for the output formation only
    /// ([`Perturbation::sample_rows`]: δτ = δu − Kp δe), the system's input
    /// vector left as the last [`Perturbation::set_inputs`] set it: for a
    /// fidelity that integrates elsewhere and only forms its outputs here
    /// (the `ami` fidelity). No allocation.
    pub fn hold_du(&mut self, du: &[f64]) {
        self.du.copy_from_slice(du);
    }

    /// Re-solve δq̈ at the state's time for the held inputs, after they jumped
    /// at a communication point ([`GenAlpha::reaccelerate`]: a shifted by
    /// the same change). Without it the response to a held (zero-order-hold)
    /// input is only first-order accurate in the step. The quasi-static
    /// variants (no inertia on the flexible DOFs, M0 singular) are left as
    /// they are: their response to input jumps stays first order. No
    /// allocation; error (state unchanged): a singular M0.
    pub fn reaccelerate(&mut self) -> Result<(), Diverged> {
        if !self.terms.flexible_dynamics {
            return Ok(());
        }
        let (stepper, state, sys) = self.parts();
        let t = state.t;
        stepper.reaccelerate(&sys, state).map_err(|e| Diverged {
            time: t,
            message: format!("re-solving the accelerations for the new inputs at t = {t} s: {e}"),
        })
    }

    /// Make sure the tables (and mode table) cover `t_end` (allocates when
    /// they must grow). Nothing is done, copied or forgotten when they
    /// already hold every time up to `t_end` ([`Tables::covers`]: also
    /// beyond their end once the nominal motion is at rest there).
    pub fn cover(&mut self, t_end: f64) -> Result<(), PerturbationError> {
        if !self.tab.covers(t_end) {
            // the matrices the stepper keeps per time are no longer the
            // tables' at the old end (clamped there: a + 1·(b − a), after
            // the extension b, not always the same bits)
            self.stepper.reset_cache();
            Arc::make_mut(&mut self.tab).extend(&mut self.lin, t_end)?;
        }
        if self.modes.omega2.len() < self.modes.r * self.tab.len() {
            Arc::make_mut(&mut self.modes).extend(
                &self.tab,
                self.terms,
                &self.kp_dof,
                &self.active,
            )?;
        }
        Ok(())
    }

    /// Forget the matrices and factors the stepper keeps (after the state
    /// was set from outside, e.g. a restored FMU state): the next step
    /// computes them as a fresh instance would.
    pub fn forget_stepper_cache(&mut self) {
        self.stepper.reset_cache();
    }

    /// One generalised-α step of h to `t_next` (= t + h). On failure the
    /// state is left at the last good time and the reason names the time,
    /// the offending DOF and the lowest (negative) stiffness eigenvalue.
    pub fn step(&mut self, h: f64, t_next: f64) -> Result<(), Diverged> {
        self.keep_good();
        match self.try_step(h, t_next) {
            Ok(()) => Ok(()),
            Err(why) => {
                let time = self.good.t;
                self.roll_back();
                Err(Diverged {
                    time,
                    message: self.divergence_message(t_next, &why),
                })
            }
        }
    }

    /// Keep the state as the one [`Perturbation::roll_back`] returns to (no
    /// allocation).
    pub fn keep_good(&mut self) {
        self.good.copy_from(&self.state);
    }

    /// One generalised-α step of h to `t_next` without going back: Err(why)
    /// if the step failed or its state is non-finite or beyond the validity
    /// bounds (the state is then the refused one).
    pub fn try_step(&mut self, h: f64, t_next: f64) -> Result<(), String> {
        let (stepper, state, sys) = self.parts();
        let res = stepper.step_h(&sys, state, h, t_next);
        let failure = match res {
            Err(e) => Some(e.to_string()),
            Ok(()) if !self.state.is_finite() => Some("the state became non-finite".to_string()),
            Ok(()) => self.bound_violation(),
        };
        failure.map_or(Ok(()), Err)
    }

    /// Go back to the state of the last [`Perturbation::keep_good`].
    pub fn roll_back(&mut self) {
        self.state.copy_from(&self.good);
    }

    /// The first DOF of the state whose |δq| exceeds its validity bound
    /// ([`validity_bounds`] × `maxDeviation`: a diverging state), as a
    /// message; None if all lie within.
    pub fn bound_violation(&self) -> Option<String> {
        self.deviation_violation(&self.state.q)
    }

    /// [`Perturbation::bound_violation`] of any deviation δq (length n),
    /// e.g. the nonlinear state minus the nominal one.
    pub fn deviation_violation(&self, dq: &[f64]) -> Option<String> {
        let s = self.bound_scale;
        dq.iter()
            .enumerate()
            .find(|(k, v)| v.is_nan() || v.abs() > s * self.bounds[*k])
            .map(|(k, v)| {
                format!(
                    "|{}| = {:.4e} exceeds the bound {:.4} (maxDeviation = {s} times {:.4}) beyond which the first-order perturbation is meaningless",
                    self.dof_names[k],
                    v.abs(),
                    s * self.bounds[k],
                    self.bounds[k]
                )
            })
    }

    /// Set the parameter `maxDeviation` [1] (> 0): the validity bounds are
    /// `scale` × [`validity_bounds`].
    pub fn set_bound_scale(&mut self, scale: f64) {
        self.bound_scale = scale;
    }

    /// The parameter `maxDeviation` [1] the validity bounds are scaled by.
    pub fn bound_scale(&self) -> f64 {
        self.bound_scale
    }

    /// "perturbation diverged in the step to t: why; what the stiffness
    /// eigenvalues say" (the first negative ω² along the tables, if any).
    pub fn divergence_message(&self, t: f64, why: &str) -> String {
        let (i, _) = self.tab.locate(t);
        let neg = self.modes.first_negative(i + 1);
        let stiff = match neg {
            Some((i0, _)) => {
                let now = self.modes.at(i.min(self.tab.len() - 1), 0);
                format!(
                    "the stiffness of the {} variant ({}) has a negative eigenvalue: \
                     omega^2 = {:.4} rad^2/s^2 at t = {:.3} s (first negative at t = {:.3} s, \
                     omega^2 = {:.4} rad^2/s^2)",
                    self.cfg.stiffening.name(),
                    self.cfg.stiffening.description(),
                    now,
                    self.tab.time(i),
                    self.tab.time(i0),
                    self.modes.at(i0, 0)
                )
            }
            None => format!(
                "the stiffness of the {} variant stays positive definite",
                self.cfg.stiffening.name()
            ),
        };
        format!("perturbation diverged in the step to t = {t:.4} s: {why}; {stiff}")
    }

    /// Write the outputs at the current state's time.
    /// The validity bound of every DOF (|δq_k| above it: diverged) [m or rad].
    pub fn bounds(&self) -> &[f64] {
        &self.bounds
    }

    /// Number of output rows linear in the state ([`Perturbation::output_rows_at`]):
    /// one per joint column (scene order), then the 3·(points + 1) rows of
    /// the position deviations (x, y, z per output point in the joint
    /// frame, then the joint node J).
    pub fn output_row_count(&self) -> usize {
        self.lin.nominal.joints.len() + self.tab.dfx.width / self.tab.n.max(1)
    }

    /// The output rows at grid record i as y = C_q δq + C_q̇ δq̇ + C_q̈ δq̈
    /// (each rows × n, row-major, overwritten): a prescribed joint's δτ =
    /// rk δq + rc δq̇ + rm δq̈ (rc, rm only where the variant integrates the
    /// DOF's dynamics), an actuated joint's δe = δq_dof, the position rows
    /// dfx δq. Interpolated linearly in t, these give [`Perturbation::sample`].
    pub fn output_rows_at(&self, i: usize, cq: &mut [f64], cqd: &mut [f64], cqdd: &mut [f64]) {
        let tab = &self.tab;
        let n = tab.n;
        cq.fill(0.0);
        cqd.fill(0.0);
        cqdd.fill(0.0);
        let nj = self.lin.nominal.joints.len();
        for (c, j) in self.lin.nominal.joints.iter().enumerate() {
            match j.role {
                JointRole::Prescribed { index } => {
                    for k in 0..n {
                        let e = index * n + k;
                        cq[c * n + k] = tab.rk.at(i)[e];
                        if self.terms.flexible_dynamics || !self.flexible[k] {
                            cqd[c * n + k] = tab.rc.at(i)[e];
                            cqdd[c * n + k] = tab.rm.at(i)[e];
                        }
                    }
                }
                JointRole::Actuated { dof, .. } => cq[c * n + dof] = 1.0,
            }
        }
        let dfx = tab.dfx.at(i);
        cq[nj * n..nj * n + dfx.len()].copy_from_slice(dfx);
    }

    /// The outputs at the state's time: the output rows interpolated in t
    /// and applied to δq, δq̇, δq̈, then [`Perturbation::sample_rows`].
    /// Allocation-free for any number of output rows.
    pub fn sample(&mut self, out: &mut Outputs) {
        // the instance's row buffer, taken out for the duration (no
        // allocation: it has the row count since construction)
        let mut lin = std::mem::take(&mut self.rows);
        lin.resize(self.output_row_count(), 0.0);
        self.output_rows_now(&mut lin);
        self.sample_rows(&lin, out);
        self.rows = lin;
    }

    /// The output rows ([`Perturbation::output_rows_at`]) interpolated at
    /// the state's time, applied to the state, into `lin`.
    fn output_rows_now(&self, lin: &mut [f64]) {
        let t = self.state.t;
        let tab = &self.tab;
        let n = tab.n;
        let (i, w) = tab.locate(t);
        let s = &self.state;
        let nj = self.lin.nominal.joints.len();
        let count = lin.len();
        for (c, j) in self.lin.nominal.joints.iter().enumerate() {
            lin[c] = match j.role {
                JointRole::Prescribed { index } => {
                    let mut d = 0.0;
                    for k in 0..n {
                        let e = index * n + k;
                        d += tab.rk.lerp(i, w, e) * s.q[k];
                        if self.terms.flexible_dynamics || !self.flexible[k] {
                            d += tab.rc.lerp(i, w, e) * s.qd[k] + tab.rm.lerp(i, w, e) * s.qdd[k];
                        }
                    }
                    d
                }
                JointRole::Actuated { dof, .. } => s.q[dof],
            };
        }
        for r in 0..count - nj {
            let mut d = 0.0;
            for k in 0..n {
                d += tab.dfx.lerp(i, w, r * n + k) * s.q[k];
            }
            lin[nj + r] = d;
        }
    }

    /// The outputs at the state's time from the values of the output rows
    /// ([`Perturbation::output_rows_at`], interpolated at that time) and the
    /// held inputs.
    pub fn sample_rows(&self, lin: &[f64], out: &mut Outputs) {
        let t = self.state.t;
        let tab = &self.tab;
        let (i, w) = tab.locate(t);
        let nj = self.lin.nominal.joints.len();
        // e0 of the frame joint, as `frame_angle` would evaluate it again
        let frame = self.lin.frame_joint();
        let mut angle = 0.0;
        for (c, j) in self.lin.nominal.joints.iter().enumerate() {
            let e0 = j.motion.eval(t)[0];
            if frame == Some(c) {
                angle = e0;
            }
            match j.role {
                JointRole::Prescribed { index } => {
                    let d = lin[c];
                    out.de[c] = 0.0;
                    out.dtau[c] = d;
                    out.e[c] = e0;
                    out.tau[c] = tab.tau0.lerp(i, w, index) + d;
                }
                JointRole::Actuated { actuator, .. } => {
                    let de = lin[c];
                    let du = self.du[actuator] - self.cfg.kp[actuator] * de;
                    out.de[c] = de;
                    out.dtau[c] = du;
                    out.e[c] = e0 + de;
                    out.tau[c] = tab.u0.lerp(i, w, actuator) + du;
                }
            }
        }
        // r_P = r_J0 + δr_J + R(e0_J)(l0 + δl) from the tabulated offsets
        // l0 and transfer rows (in the joint frame) and the joint node's
        let np = out.points.len();
        let pos = |r: usize| -> ([f64; 3], [f64; 3]) {
            let v0 = [0, 1, 2].map(|c| tab.x0.lerp(i, w, 3 * r + c));
            let d = [0, 1, 2].map(|c| lin[nj + 3 * r + c]);
            (v0, d)
        };
        let g = &self.lin.geometry;
        let sc = angle.sin_cos();
        let (rj0, drj) = pos(np);
        let ej = frame.map_or(0.0, |j| out.e[j]);
        for k in 0..np {
            let (l0, dl) = pos(k);
            let (o0, od) = (g.rotate_sin_cos(sc, l0), g.rotate_sin_cos(sc, dl));
            let rj = [0, 1, 2].map(|i| rj0[i] + drj[i]);
            let r = [0, 1, 2].map(|i| rj[i] + o0[i] + od[i]);
            let dr = [0, 1, 2].map(|i| drj[i] + od[i]);
            out.points[k] = PointOutput {
                r,
                dr,
                v: g.transverse(k, r, rj, ej),
            };
        }
        for (r, o) in out.omega.iter_mut().enumerate() {
            *o = if r < self.modes.r {
                let a = self.modes.at(i, r);
                let b = if w > 0.0 { self.modes.at(i + 1, r) } else { a };
                super::modes::signed_frequency(a + w * (b - a))
            } else {
                f64::NAN
            };
        }
    }
}
