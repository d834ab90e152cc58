//! Nonlinear time integration: implicit generalised-α (Chung–Hulbert in the
//! Arnold–Brüls form, parameters shared with [`crate::integrator`]) on
//! R(q, q̇, q̈, t, u) = 0, with (modified) Newton iterations on q̈_{n+1}:
//!
//! ```text
//!   q_{n+1} = q_n + h q̇_n + h²(½ − β) a_n + h² β a_{n+1}
//!   q̇_{n+1} = q̇_n + h (1 − γ) a_n + h γ a_{n+1}
//!   (1 − α_m) a_{n+1} + α_m a_n = (1 − α_f) q̈_{n+1} + α_f q̈_n
//!   iteration matrix S = M0 + γ' C0 + β' K,  γ' = hγ(1−α_f)/(1−α_m),
//!                                          β' = h²β(1−α_f)/(1−α_m)
//! ```
//!
//! Stopping rule (contract). An iteration ends when every acceleration
//! increment Δq̈_k, read as the displacement it makes over the step
//! τ = max(h, τ_N) ([`NewtonOptions::time_scale`]),
//!
//! ```text
//!   τ² β (1−α_f)/(1−α_m) |Δq̈_k| ≤ atol + rtol |q_k|,
//! ```
//!
//! is within the tolerance. For h ≥ τ_N that is the increment of q itself
//! (β'|Δq̈_k|). For h < τ_N it is a test at acceleration level with a bound
//! independent of h. Why: an acceleration error δa left in a step moves
//! q̇ by hγδa and q by β'δa, and the next steps carry both on, so over a
//! run of duration T the errors add up to about T δa in q̇ and T² δa in q,
//! whatever the number of steps. A bound on the increment of q alone
//! (δa ≲ tol/h²) lets that error grow as 1/h², until an iteration stops
//! after its first increment and smaller steps give worse results. With
//! τ_N the accepted δa, and the error it leaves, stop growing below τ_N.
//! `atol` and `rtol` keep their meaning [m or rad]: the displacement the
//! increment makes over τ.
//!
//! Modified Newton: the factorised S is reused across iterations and steps
//! while the contraction rate stays below [`NewtonOptions::max_rate`]; it is
//! refreshed (new tangent) on slow convergence or when h changes. ρ∞ < 1
//! damps unresolved stiff (axial) modes, so they do not force tiny steps.
//! The step reads like the slides: kinematics → mass matrix → forces →
//! accelerations → integration; nothing is allocated in [`Simulator::step`].

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::fmt;
use std::sync::Arc;

use super::dense::Lu;
use super::dynamics::{tangent, tangent_parts, Evaluator, Inputs, Tangent, TangentWork};
use super::kinematics::KinematicsError;
use super::model::Mechanism;
use crate::integrator::GenAlphaParams;

/// Newton controls of the implicit step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NewtonOptions {
    /// Converged when every increment, as the displacement |Δq_k| it makes
    /// over max(h, `time_scale`) (module doc), is ≤ atol + rtol·|q_k|
    /// [m or rad]; for h ≥ `time_scale` the increment of q itself.
    pub atol: f64,
    pub rtol: f64,
    /// Time scale τ_N [s] of the test: for steps h < τ_N the acceleration
    /// increment is tested as if the step were τ_N, so the accepted
    /// acceleration error does not grow as h shrinks (0: the increment of
    /// q at every h, whose accepted acceleration error grows as 1/h²).
    pub time_scale: f64,
    /// Iterations with one matrix before it is refreshed.
    pub max_iterations: usize,
    /// Contraction ratio ‖Δ_k‖/‖Δ_{k−1}‖ above which the matrix is refreshed.
    pub max_rate: f64,
}

impl Default for NewtonOptions {
    fn default() -> Self {
        NewtonOptions {
            atol: 1e-10,
            rtol: 1e-9,
            time_scale: 3e-3,
            max_iterations: 8,
            max_rate: 0.3,
        }
    }
}

/// Counters of the integration.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    pub steps: usize,
    pub newton_iterations: usize,
    pub residual_evaluations: usize,
    pub tangent_evaluations: usize,
    pub factorizations: usize,
}

/// Why the integration failed.
#[derive(Clone, Debug, PartialEq)]
pub enum SimError {
    Kinematics(KinematicsError),
    /// Newton did not converge even with a fresh iteration matrix.
    NoConvergence {
        time: f64,
        iterations: usize,
        increment: f64,
    },
    /// The iteration matrix (or M0 at start) is singular.
    Singular {
        time: f64,
        what: &'static str,
    },
    /// A non-finite value appeared.
    NonFinite {
        time: f64,
    },
    Input(String),
}

impl fmt::Display for SimError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SimError::Kinematics(e) => e.fmt(f),
            SimError::NoConvergence {
                time,
                iterations,
                increment,
            } => write!(
                f,
                "step to t = {time} s: Newton did not converge in {iterations} iterations \
                 (last increment {increment:e}); reduce the step size"
            ),
            SimError::Singular { time, what } => {
                write!(f, "t = {time} s: singular {what}")
            }
            SimError::NonFinite { time } => write!(f, "t = {time} s: non-finite state"),
            SimError::Input(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for SimError {}

impl From<KinematicsError> for SimError {
    fn from(e: KinematicsError) -> Self {
        SimError::Kinematics(e)
    }
}

/// The dynamic state: q, q̇, q̈, the generalised-α variable a, t, and the
/// nodal coordinates x, ẋ (n_coords) of the last evaluation.
/// `clone_from` reuses the vectors (no allocation between states of one
/// mechanism: the simulator keeps the state at the start of every step).
#[derive(Debug, PartialEq)]
pub struct State {
    pub t: f64,
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub qdd: Vec<f64>,
    pub a: Vec<f64>,
    pub x: Vec<f64>,
    pub xd: Vec<f64>,
}

impl Clone for State {
    fn clone(&self) -> State {
        State {
            t: self.t,
            q: self.q.clone(),
            qd: self.qd.clone(),
            qdd: self.qdd.clone(),
            a: self.a.clone(),
            x: self.x.clone(),
            xd: self.xd.clone(),
        }
    }
    fn clone_from(&mut self, o: &State) {
        self.t = o.t;
        self.q.clone_from(&o.q);
        self.qd.clone_from(&o.qd);
        self.qdd.clone_from(&o.qdd);
        self.a.clone_from(&o.a);
        self.x.clone_from(&o.x);
        self.xd.clone_from(&o.xd);
    }
}

/// Nonlinear simulation of one mechanism.
pub struct Simulator {
    mech: Arc<Mechanism>,
    params: GenAlphaParams,
    opts: NewtonOptions,
    state: State,
    /// State at the start of the step (restored on failure).
    prev: State,
    u: Vec<f64>,
    ev: Evaluator<f64>,
    tw: TangentWork,
    tan: Tangent,
    s: Vec<f64>,
    lu: Lu<f64>,
    /// M0 at the current state and its LU (for the consistent accelerations,
    /// [`Simulator::reaccelerate`]); kept apart from `tan`/`lu`, which belong
    /// to the modified-Newton iteration matrix.
    tan_m: Tangent,
    lu_m: Lu<f64>,
    /// h the factorised matrix belongs to (NaN: none).
    lu_h: f64,
    r: Vec<f64>,
    dx: Vec<f64>,
    /// Generalised forces on the DOFs [N, N m] added to the right-hand side
    /// (e.g. an internal excitation on flexible DOFs); held like `u`.
    f_dof: Vec<f64>,
    /// Linear springs on the DOFs: stiffness k_i [N/m or N m/rad] and
    /// reference r_i; generalised force −k_i (q_i − r_i), treated implicitly.
    spring_k: Vec<f64>,
    spring_ref: Vec<f64>,
    /// The point the tangent behind the factorised iteration matrix was
    /// evaluated at (for bit-exact continuation after a restore).
    mp: MatrixPoint,
    stats: Stats,
}

/// Where the iteration matrix of the modified Newton method came from: the
/// tangent at (t, q, q̇, q̈) with the kinematics started from `x`, combined
/// for step size `h`. Saving it with the [`State`] and handing both to
/// [`Simulator::restore_with_matrix`] makes a restored simulator continue
/// bit for bit like the original (the modified Newton iterates depend on the
/// matrix, not only on the state).
#[derive(Clone, Debug, PartialEq)]
pub struct MatrixPoint {
    /// False: no matrix yet (it is built at the next step).
    pub valid: bool,
    pub t: f64,
    /// Step size the matrix was factorised for [s].
    pub h: f64,
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub qdd: Vec<f64>,
    pub x: Vec<f64>,
}

impl Simulator {
    /// Start at rest in the initial configuration at t0 (q = 0, q̇ = 0),
    /// with consistent accelerations q̈0 = −M0⁻¹ R(q, q̇, 0).
    pub fn new(
        mech: Arc<Mechanism>,
        params: GenAlphaParams,
        opts: NewtonOptions,
        t0: f64,
    ) -> Result<Self, SimError> {
        let mut sim = Self::unstarted(mech, params, opts, t0);
        sim.reinitialize(t0)?;
        Ok(sim)
    }

    /// The workspace of [`Simulator::new`] without its start: the state
    /// (q = q̇ = q̈ = 0 at t0 in the initial configuration) is not made
    /// consistent, for a caller who sets it next with
    /// [`Simulator::set_state`] or [`Simulator::restore`] (each computes
    /// what `new` would, at the state it is given). Stepping before that
    /// integrates from the inconsistent rest state. Allocates; never fails.
    pub fn unstarted(
        mech: Arc<Mechanism>,
        params: GenAlphaParams,
        opts: NewtonOptions,
        t0: f64,
    ) -> Self {
        let n = mech.n_dofs();
        let nc = mech.n_coords();
        let zero = vec![0.0; n];
        let state = State {
            t: t0,
            q: zero.clone(),
            qd: zero.clone(),
            qdd: zero.clone(),
            a: zero.clone(),
            x: mech.initial_coords().to_vec(),
            xd: vec![0.0; nc],
        };
        Simulator {
            ev: Evaluator::new(&mech),
            tw: TangentWork::new(&mech),
            tan: Tangent::new(n),
            s: vec![0.0; n * n],
            lu: Lu::new(n),
            tan_m: Tangent::new(n),
            lu_m: Lu::new(n),
            lu_h: f64::NAN,
            r: zero.clone(),
            f_dof: zero.clone(),
            spring_k: zero.clone(),
            spring_ref: zero.clone(),
            mp: MatrixPoint {
                valid: false,
                t: f64::NAN,
                h: f64::NAN,
                q: zero.clone(),
                qd: zero.clone(),
                qdd: zero.clone(),
                x: vec![0.0; nc],
            },
            dx: zero,
            u: vec![0.0; mech.n_actuators()],
            prev: state.clone(),
            state,
            params,
            opts,
            mech,
            stats: Stats::default(),
        }
    }

    /// Newton start of the next kinematics solve: nodal coordinates `x`
    /// (length `n_coords`) near the configuration of the next
    /// [`Simulator::set_state`], e.g. the nominal configuration at a late
    /// start time reached by continuation along the nominal motion.
    pub fn seed_coordinates(&mut self, x: &[f64]) {
        self.ev.kin.x.copy_from_slice(x);
    }

    /// Set q, q̇ (and t) and recompute consistent accelerations.
    pub fn set_state(&mut self, t: f64, q: &[f64], qd: &[f64]) -> Result<(), SimError> {
        self.state.q.copy_from_slice(q);
        self.state.qd.copy_from_slice(qd);
        self.reinitialize(t)
    }

    fn reinitialize(&mut self, t: f64) -> Result<(), SimError> {
        let mech = self.mech.clone();
        self.state.t = t;
        self.state.qdd.fill(0.0);
        self.state.a.fill(0.0);
        self.reaccelerate()?;
        let inp = Inputs {
            t,
            u: &self.u,
            load_scale: 1.0,
        };
        let st = &mut self.state;
        self.ev
            .residual(&mech, &st.q, &st.qd, &st.qdd, inp, &mut self.r)?;
        st.x.copy_from_slice(&self.ev.kin.x);
        st.xd.copy_from_slice(&self.ev.kin.xd);
        self.lu_h = f64::NAN;
        self.mp.valid = false;
        self.prev = self.state.clone();
        Ok(())
    }

    /// Consistent accelerations for the held inputs at the current state:
    /// q̈ ← q̈ + Δ, a ← a + Δ with M0 Δ = −(R(q, q̇, q̈, u) − f), exact because
    /// R is linear in q̈. Call it after the inputs jumped at a communication
    /// point (zero-order hold): the generalised-α history a − q̈ is kept and
    /// the response to the held input is second-order accurate (without it,
    /// first order). Costs one residual, one M0 (n directional derivatives)
    /// and one LU; allocates nothing; leaves the iteration matrix and the
    /// evaluator's kinematics untouched. Error (state unchanged): a singular
    /// M0 or a kinematics failure.
    pub fn reaccelerate(&mut self) -> Result<(), SimError> {
        let n = self.mech.n_dofs();
        let inp = Inputs {
            t: self.state.t,
            u: &self.u,
            load_scale: 1.0,
        };
        let st = &self.state;
        tangent_parts(
            &self.mech,
            &self.ev,
            &mut self.tw,
            &st.q,
            &st.qd,
            &st.qdd,
            inp,
            [false, false, true],
            &mut self.tan_m,
        )?;
        self.stats.tangent_evaluations += 1;
        self.lu_m
            .factor(&self.tan_m.m)
            .map_err(|_| SimError::Singular {
                time: self.state.t,
                what: "mass matrix M0 (a DOF without inertia?)",
            })?;
        let r = self.tw.residual();
        for i in 0..n {
            self.dx[i] = self.dof_force(i) - r[i];
        }
        self.lu_m.solve(&mut self.dx);
        let st = &mut self.state;
        for i in 0..n {
            st.qdd[i] += self.dx[i];
            st.a[i] += self.dx[i];
        }
        Ok(())
    }

    /// Continue from a saved [`State`] (a clone of [`Simulator::state`] of a
    /// simulator of the same mechanism): q, q̇, q̈, a, t and the nodal
    /// coordinates x (the Newton start of the kinematics, so the same
    /// assembly branch is found) are restored; the iteration matrix is
    /// refreshed at the next step.
    pub fn restore(&mut self, s: &State) -> Result<(), SimError> {
        if s.q.len() != self.state.q.len() || s.x.len() != self.state.x.len() {
            return Err(SimError::Input(format!(
                "saved state has {} DOFs and {} coordinates (expected {} and {})",
                s.q.len(),
                s.x.len(),
                self.state.q.len(),
                self.state.x.len()
            )));
        }
        self.state.clone_from(s);
        self.ev.kin.x.copy_from_slice(&s.x);
        let mech = self.mech.clone();
        let inp = Inputs {
            t: s.t,
            u: &self.u,
            load_scale: 1.0,
        };
        let st = &self.state;
        self.ev
            .residual(&mech, &st.q, &st.qd, &st.qdd, inp, &mut self.r)?;
        self.lu_h = f64::NAN;
        self.mp.valid = false;
        self.prev.clone_from(&self.state);
        Ok(())
    }

    /// Actuator inputs u (held constant over the next steps).
    pub fn set_inputs(&mut self, u: &[f64]) -> Result<(), SimError> {
        copy_finite(&mut self.u, u, "actuator inputs")
    }

    /// Generalised forces f on the DOFs (added to the right-hand side of
    /// M̄ q̈ = …, held constant over the next steps; one per DOF, in the
    /// order of [`Mechanism::dofs`]).
    pub fn set_dof_forces(&mut self, f: &[f64]) -> Result<(), SimError> {
        copy_finite(&mut self.f_dof, f, "DOF forces")
    }

    /// Linear springs on the DOFs, stiffness k_i ≥ 0 [N/m or N m/rad] (one
    /// per DOF; 0: none): the generalised force −k_i (q_i − r_i) with the
    /// reference r of [`Simulator::set_spring_reference`] joins the
    /// right-hand side, and k_i the stiffness of the iteration matrix, so the
    /// spring is integrated implicitly like the elastic forces (second order,
    /// no step-size limit from k). A change of k refactorises at the next
    /// step. Not part of [`Simulator::energy`].
    pub fn set_dof_springs(&mut self, k: &[f64]) -> Result<(), SimError> {
        if k.len() != self.spring_k.len() || k.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(SimError::Input(format!(
                "expected {} finite spring stiffnesses >= 0, got {k:?}",
                self.spring_k.len()
            )));
        }
        if self.spring_k != k {
            self.spring_k.copy_from_slice(k);
            self.lu_h = f64::NAN;
            self.mp.valid = false;
        }
        Ok(())
    }

    /// The spring references r (one per DOF), held until the next call: set
    /// them to their values at the end time of the next step (and at the
    /// current time before [`Simulator::reaccelerate`]).
    pub fn set_spring_reference(&mut self, r: &[f64]) -> Result<(), SimError> {
        copy_finite(&mut self.spring_ref, r, "spring references")
    }

    /// The generalised force on DOF i besides the residual: f_i − k_i (q_i − r_i).
    fn dof_force(&self, i: usize) -> f64 {
        self.f_dof[i] - self.spring_k[i] * (self.state.q[i] - self.spring_ref[i])
    }

    /// The point of the current iteration matrix (with `h` = the step size it
    /// is factorised for), to be saved beside [`Simulator::state`].
    pub fn matrix_point(&self) -> MatrixPoint {
        let mut mp = self.mp.clone();
        mp.h = self.lu_h;
        mp.valid = mp.valid && self.lu_h.is_finite();
        mp
    }

    /// [`Simulator::restore`], then rebuild the iteration matrix at the saved
    /// `mp` (from [`Simulator::matrix_point`]) so that the continuation is
    /// bit-identical to the uninterrupted run.
    pub fn restore_with_matrix(&mut self, s: &State, mp: &MatrixPoint) -> Result<(), SimError> {
        self.restore(s)?;
        if !mp.valid {
            return Ok(());
        }
        let n = self.mech.n_dofs();
        if mp.q.len() != n || mp.x.len() != self.state.x.len() || !(mp.h.is_finite() && mp.h > 0.0)
        {
            return Err(SimError::Input(format!(
                "saved iteration-matrix point has {} DOFs, {} coordinates and h = {} (expected {}, {} and h > 0)",
                mp.q.len(),
                mp.x.len(),
                mp.h,
                n,
                self.state.x.len()
            )));
        }
        let mech = self.mech.clone();
        let inp = Inputs {
            t: mp.t,
            u: &self.u,
            load_scale: 1.0,
        };
        self.ev.kin.x.copy_from_slice(&mp.x);
        tangent(
            &mech,
            &self.ev,
            &mut self.tw,
            &mp.q,
            &mp.qd,
            &mp.qdd,
            inp,
            &mut self.tan,
        )?;
        self.factor(mp.h, n)?;
        self.mp.clone_from(mp);
        // back to the restored state's kinematics
        self.ev.kin.x.copy_from_slice(&s.x);
        let inp = Inputs {
            t: s.t,
            u: &self.u,
            load_scale: 1.0,
        };
        let st = &self.state;
        self.ev
            .residual(&mech, &st.q, &st.qd, &st.qdd, inp, &mut self.r)?;
        Ok(())
    }

    pub fn state(&self) -> &State {
        &self.state
    }
    /// The Newton controls of the next steps.
    pub fn newton_options(&self) -> NewtonOptions {
        self.opts
    }

    /// Change the Newton tolerances [m or rad] for the next steps (the
    /// stopping rule of the module doc; the state and the iteration matrix
    /// do not depend on them, so a change between steps is safe). No
    /// allocation.
    pub fn set_newton_tolerances(&mut self, atol: f64, rtol: f64) {
        self.opts.atol = atol;
        self.opts.rtol = rtol;
    }

    pub fn stats(&self) -> Stats {
        self.stats
    }
    pub fn mechanism(&self) -> &Arc<Mechanism> {
        &self.mech
    }
    /// The evaluator of the last converged point (kinematics, λ, stresses).
    pub fn evaluator(&self) -> &Evaluator<f64> {
        &self.ev
    }
    /// The last tangent (M0, C0, K).
    pub fn last_tangent(&self) -> &Tangent {
        &self.tan
    }
    /// Total energy T + V [J] at the current state.
    pub fn energy(&self) -> (f64, f64) {
        (
            self.ev.kinetic_energy(&self.mech),
            self.ev.potential_energy(&self.mech),
        )
    }

    fn refresh(&mut self, h: f64) -> Result<(), SimError> {
        let mech = self.mech.clone();
        let n = mech.n_dofs();
        {
            let (st, mp) = (&self.state, &mut self.mp);
            mp.t = st.t;
            mp.q.copy_from_slice(&st.q);
            mp.qd.copy_from_slice(&st.qd);
            mp.qdd.copy_from_slice(&st.qdd);
            mp.x.copy_from_slice(&self.ev.kin.x);
            mp.valid = true;
        }
        let inp = Inputs {
            t: self.state.t,
            u: &self.u,
            load_scale: 1.0,
        };
        let st = &self.state;
        tangent(
            &mech,
            &self.ev,
            &mut self.tw,
            &st.q,
            &st.qd,
            &st.qdd,
            inp,
            &mut self.tan,
        )?;
        self.stats.tangent_evaluations += 1;
        self.factor(h, n)
    }

    fn factor(&mut self, h: f64, n: usize) -> Result<(), SimError> {
        let p = self.params;
        let c = (1.0 - p.alpha_f) / (1.0 - p.alpha_m);
        let (gp, bp) = (h * p.gamma * c, h * h * p.beta * c);
        for i in 0..n * n {
            self.s[i] = self.tan.m[i] + gp * self.tan.c[i] + bp * self.tan.k[i];
        }
        for i in 0..n {
            self.s[i * n + i] += bp * self.spring_k[i];
        }
        self.stats.factorizations += 1;
        self.lu.factor(&self.s).map_err(|_| SimError::Singular {
            time: self.state.t,
            what: "iteration matrix",
        })?;
        self.lu_h = h;
        Ok(())
    }

    /// Advance by h [s]. On error the state is restored to the start of the
    /// step (and may be retried with a smaller h).
    pub fn step(&mut self, h: f64) -> Result<(), SimError> {
        if !(h.is_finite() && h > 0.0) {
            return Err(SimError::Input(format!("step size {h} (expected > 0)")));
        }
        self.prev.clone_from(&self.state);
        match self.try_step(h) {
            Ok(()) => {
                self.stats.steps += 1;
                Ok(())
            }
            Err(e) => {
                self.state.clone_from(&self.prev);
                self.lu_h = f64::NAN;
                self.mp.valid = false;
                // restore the kinematics of the start point
                let mech = self.mech.clone();
                self.ev.kin.x.copy_from_slice(&self.state.x);
                let inp = Inputs {
                    t: self.state.t,
                    u: &self.u,
                    load_scale: 1.0,
                };
                let st = &self.state;
                let _ = self
                    .ev
                    .residual(&mech, &st.q, &st.qd, &st.qdd, inp, &mut self.r);
                Err(e)
            }
        }
    }

    fn try_step(&mut self, h: f64) -> Result<(), SimError> {
        let mech = self.mech.clone();
        let n = mech.n_dofs();
        let p = self.params;
        let c = (1.0 - p.alpha_f) / (1.0 - p.alpha_m);
        let (gp, bp) = (h * p.gamma * c, h * h * p.beta * c);
        // the displacement an acceleration increment stands for in the test
        let tau = h.max(self.opts.time_scale);
        let bt = tau * tau * p.beta * c;
        let t1 = self.state.t + h;
        // kinematics predictor for the nodal coordinates
        self.ev.kin.predict(&mech, h);
        // predictor: q̈_{n+1} = q̈_n
        {
            let st = &mut self.state;
            for i in 0..n {
                let a1 = (p.alpha_f * st.qdd[i] - p.alpha_m * st.a[i]
                    + (1.0 - p.alpha_f) * st.qdd[i])
                    / (1.0 - p.alpha_m);
                st.q[i] += h * st.qd[i] + h * h * ((0.5 - p.beta) * st.a[i] + p.beta * a1);
                st.qd[i] += h * ((1.0 - p.gamma) * st.a[i] + p.gamma * a1);
                st.a[i] = a1;
            }
            st.t = t1;
        }
        if self.lu_h != h {
            if self.lu_h.is_nan() {
                self.refresh_at_current(h)?;
            } else {
                self.factor(h, n)?;
            }
        }
        let mut fresh = false;
        let mut iters = 0;
        let mut total = 0;
        let mut prev_norm = f64::INFINITY;
        loop {
            let inp = Inputs {
                t: t1,
                u: &self.u,
                load_scale: 1.0,
            };
            let st = &self.state;
            self.ev
                .residual(&mech, &st.q, &st.qd, &st.qdd, inp, &mut self.r)?;
            self.stats.residual_evaluations += 1;
            for i in 0..n {
                self.dx[i] = self.dof_force(i) - self.r[i];
            }
            self.lu.solve(&mut self.dx);
            let mut err = 0.0f64;
            let mut norm = 0.0f64;
            {
                let st = &mut self.state;
                for i in 0..n {
                    let d = self.dx[i];
                    st.qdd[i] += d;
                    st.a[i] += c * d;
                    st.q[i] += bp * d;
                    st.qd[i] += gp * d;
                    norm = norm.max((bp * d).abs());
                    let dq = (bt * d).abs();
                    err = err.max(dq / (self.opts.atol + self.opts.rtol * st.q[i].abs()));
                }
            }
            if !err.is_finite() {
                return Err(SimError::NonFinite { time: t1 });
            }
            iters += 1;
            total += 1;
            self.stats.newton_iterations += 1;
            if err <= 1.0 {
                break;
            }
            let rate = norm / prev_norm;
            prev_norm = norm;
            if (rate > self.opts.max_rate && iters > 1) || iters >= self.opts.max_iterations {
                if fresh && iters >= self.opts.max_iterations {
                    return Err(SimError::NoConvergence {
                        time: t1,
                        iterations: total,
                        increment: norm,
                    });
                }
                if !fresh {
                    self.refresh(h)?;
                    fresh = true;
                    iters = 0;
                    prev_norm = f64::INFINITY;
                }
            }
            if total > 4 * self.opts.max_iterations {
                return Err(SimError::NoConvergence {
                    time: t1,
                    iterations: total,
                    increment: norm,
                });
            }
        }
        // final evaluation at the converged point (kinematics, λ for outputs)
        let inp = Inputs {
            t: t1,
            u: &self.u,
            load_scale: 1.0,
        };
        let st = &mut self.state;
        self.ev
            .residual(&mech, &st.q, &st.qd, &st.qdd, inp, &mut self.r)?;
        self.stats.residual_evaluations += 1;
        st.x.copy_from_slice(&self.ev.kin.x);
        st.xd.copy_from_slice(&self.ev.kin.xd);
        if st.q.iter().chain(&st.qd).any(|v| !v.is_finite()) {
            return Err(SimError::NonFinite { time: t1 });
        }
        Ok(())
    }

    /// Tangent at the predicted point (needs a residual evaluation first).
    fn refresh_at_current(&mut self, h: f64) -> Result<(), SimError> {
        let mech = self.mech.clone();
        let inp = Inputs {
            t: self.state.t,
            u: &self.u,
            load_scale: 1.0,
        };
        let st = &self.state;
        self.ev
            .residual(&mech, &st.q, &st.qd, &st.qdd, inp, &mut self.r)?;
        self.stats.residual_evaluations += 1;
        self.refresh(h)
    }
}

/// Copy `src` into `dst` if it has `dst`'s length and only finite values;
/// otherwise an input error naming `what` (dst unchanged).
fn copy_finite(dst: &mut [f64], src: &[f64], what: &str) -> Result<(), SimError> {
    if src.len() != dst.len() || src.iter().any(|v| !v.is_finite()) {
        return Err(SimError::Input(format!(
            "expected {} finite {what}, got {src:?}",
            dst.len()
        )));
    }
    dst.copy_from_slice(src);
    Ok(())
}
