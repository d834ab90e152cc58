//! Generalised-α time integration of linear second-order systems
//!
//! ```text
//!     M(t) q̈ + C(t) q̇ + K(t) q = f(t)
//! ```
//!
//! Method: the Chung–Hulbert generalised-α method in the form of Arnold &
//! Brüls (2007), which carries an acceleration-like variable `a` besides
//! q, q̇, q̈ and enforces the equation of motion exactly at t_{n+1}:
//!
//! ```text
//!   q_{n+1}  = q_n + h q̇_n + h²(½ − β) a_n + h² β a_{n+1}
//!   q̇_{n+1}  = q̇_n + h (1 − γ) a_n + h γ a_{n+1}
//!   (1 − α_m) a_{n+1} + α_m a_n = (1 − α_f) q̈_{n+1} + α_f q̈_n
//!   M(t_{n+1}) q̈_{n+1} + C(t_{n+1}) q̇_{n+1} + K(t_{n+1}) q_{n+1} = f(t_{n+1})
//! ```
//!
//! For constant coefficients this is the original Chung–Hulbert scheme; for
//! time-varying coefficients it stays second order without having to evaluate
//! M, C, K at the intermediate times t_{n+1−α}. The variants are data
//! ([`GenAlphaParams`]): from the spectral radius at infinity ρ∞ ∈ [0, 1],
//!
//! ```text
//!   α_m = (2ρ∞ − 1)/(ρ∞ + 1),  α_f = ρ∞/(ρ∞ + 1),
//!   γ = ½ − α_m + α_f,         β = ¼ (1 − α_m + α_f)²
//! ```
//!
//! ρ∞ = 1 is the trapezoidal rule (Newmark average acceleration, α_m = α_f = ½,
//! no numerical damping, energy-conserving for undamped linear systems);
//! ρ∞ < 1 damps the frequencies with ω h ≫ 1 by a factor ρ∞ per step while
//! keeping second order. Every ρ∞ ∈ [0, 1] gives an A-stable (unconditionally
//! stable), second-order method.
//!
//! Each step solves one dense n×n system
//! `S = M + γ' C + β' K` (γ' = hγ(1−α_f)/(1−α_m), β' = h²β(1−α_f)/(1−α_m)) by
//! LU with partial pivoting in storage allocated by [`GenAlpha::new`]; a step
//! allocates nothing. For a system that declares itself time-invariant
//! ([`SecondOrderSystem::time_invariant`]) the matrices are evaluated once and
//! the factorisation is reused while h stays the same.
//!
//! Matrices are dense, row-major `n*n` slices (`m[i*n + j]` = M_ij).

use crate::engine::dense::{dot, Lu, PivotTol};

/// Generalised-α parameters (α_m, α_f, β, γ): the method's variants as data.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GenAlphaParams {
    pub alpha_m: f64,
    pub alpha_f: f64,
    pub beta: f64,
    pub gamma: f64,
}

impl GenAlphaParams {
    /// Chung–Hulbert optimal parameters for spectral radius at infinity
    /// `rho_inf` ∈ [0, 1] (error otherwise): A-stable and second order.
    pub fn from_rho_inf(rho_inf: f64) -> Result<Self, String> {
        if !(0.0..=1.0).contains(&rho_inf) {
            return Err(format!(
                "spectral radius rho_inf = {rho_inf} is outside [0, 1]"
            ));
        }
        let alpha_m = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0);
        let alpha_f = rho_inf / (rho_inf + 1.0);
        let gamma = 0.5 - alpha_m + alpha_f;
        let beta = 0.25 * (1.0 - alpha_m + alpha_f).powi(2);
        Ok(GenAlphaParams {
            alpha_m,
            alpha_f,
            beta,
            gamma,
        })
    }

    /// The trapezoidal rule (Newmark average acceleration): ρ∞ = 1.
    pub fn trapezoidal() -> Self {
        Self::from_rho_inf(1.0).expect("rho_inf = 1 is valid")
    }
}

/// A linear second-order system `M(t) q̈ + C(t) q̇ + K(t) q = f(t)` evaluated
/// on demand, so that every plant (tabulated LTV, perturbation, modal) can use
/// the same stepper.
pub trait SecondOrderSystem {
    /// Number of degrees of freedom n.
    fn dofs(&self) -> usize;

    /// Write M(t), C(t), K(t) (row-major n×n) into `m`, `c`, `k`.
    fn matrices(&self, t: f64, m: &mut [f64], c: &mut [f64], k: &mut [f64]);

    /// Write the load f(t) (length n) into `f`.
    fn force(&self, t: f64, f: &mut [f64]);

    /// True if M, C, K do not depend on t (f may); lets the stepper reuse
    /// matrices and factorisation.
    fn time_invariant(&self) -> bool {
        false
    }

    /// M(t), C(t), K(t) and f(t) in new vectors (set-up code; allocates).
    fn dense_at(&self, t: f64) -> DenseSystem {
        let n = self.dofs();
        let mut d = DenseSystem {
            m: vec![0.0; n * n],
            c: vec![0.0; n * n],
            k: vec![0.0; n * n],
            f: vec![0.0; n],
        };
        self.matrices(t, &mut d.m, &mut d.c, &mut d.k);
        self.force(t, &mut d.f);
        d
    }
}

/// A [`SecondOrderSystem`] at one time ([`SecondOrderSystem::dense_at`]):
/// row-major n×n M, C, K and the load f.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseSystem {
    pub m: Vec<f64>,
    pub c: Vec<f64>,
    pub k: Vec<f64>,
    pub f: Vec<f64>,
}

/// The dynamic state of a generalised-α integration: everything needed to
/// continue bit-identically.
#[derive(Clone, Debug, PartialEq)]
pub struct GenAlphaState {
    /// t [s]
    pub t: f64,
    /// q
    pub q: Vec<f64>,
    /// q̇
    pub qd: Vec<f64>,
    /// q̈ (satisfies the equation of motion at t)
    pub qdd: Vec<f64>,
    /// The acceleration-like variable a of the Arnold–Brüls form.
    pub a: Vec<f64>,
}

impl GenAlphaState {
    /// A zero state of `n` DOFs at time 0.
    pub fn zeros(n: usize) -> Self {
        GenAlphaState {
            t: 0.0,
            q: vec![0.0; n],
            qd: vec![0.0; n],
            qdd: vec![0.0; n],
            a: vec![0.0; n],
        }
    }

    /// Copy `other` into `self` without allocating (same n).
    pub fn copy_from(&mut self, other: &GenAlphaState) {
        self.t = other.t;
        self.q.copy_from_slice(&other.q);
        self.qd.copy_from_slice(&other.qd);
        self.qdd.copy_from_slice(&other.qdd);
        self.a.copy_from_slice(&other.a);
    }

    /// True if every component is finite.
    pub fn is_finite(&self) -> bool {
        self.t.is_finite()
            && [&self.q, &self.qd, &self.qdd, &self.a]
                .iter()
                .all(|v| v.iter().all(|x| x.is_finite()))
    }
}

/// Why an integration step failed.
#[derive(Clone, Debug, PartialEq)]
pub enum StepFailure {
    /// The matrix to factorise (M at initialisation, S in a step) is singular
    /// (zero or non-finite pivot) at `time`.
    Singular { time: f64 },
    /// Step size h = t_next − t is not positive and finite.
    BadStep { h: f64 },
}

impl std::fmt::Display for StepFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StepFailure::Singular { time } => {
                write!(f, "singular iteration matrix at t = {time} s")
            }
            StepFailure::BadStep { h } => write!(f, "step size h = {h} s is not positive"),
        }
    }
}

/// The generalised-α stepper: parameters plus the workspace of one system
/// size, allocated up front.
#[derive(Clone, Debug)]
pub struct GenAlpha {
    params: GenAlphaParams,
    n: usize,
    m: Vec<f64>,
    c: Vec<f64>,
    k: Vec<f64>,
    /// Effective matrix S = M + cγ C + cβ K and its LU.
    s: Vec<f64>,
    lu: Lu<f64>,
    f: Vec<f64>,
    qs: Vec<f64>,
    vs: Vec<f64>,
    ak: Vec<f64>,
    rhs: Vec<f64>,
    /// LU of M (for [`GenAlpha::reaccelerate`]).
    mlu: Lu<f64>,
    /// Time-invariant system: `mlu` holds the LU of M.
    mlu_cached: bool,
    /// Time-invariant system: matrices in m, c, k are valid.
    matrices_cached: bool,
    /// Time-invariant system: `lu` holds the LU of S for this h (bits).
    lu_cached_for: Option<u64>,
    /// [`GenAlpha::keep_matrices_per_time`]: m, c, k hold the matrices at
    /// this time (bits).
    matrices_at: Option<u64>,
    keep_per_time: bool,
}

impl GenAlpha {
    /// A stepper for systems of `n` DOFs with parameters `params`.
    pub fn new(n: usize, params: GenAlphaParams) -> Self {
        GenAlpha {
            params,
            n,
            m: vec![0.0; n * n],
            c: vec![0.0; n * n],
            k: vec![0.0; n * n],
            s: vec![0.0; n * n],
            lu: Lu::new(n),
            f: vec![0.0; n],
            qs: vec![0.0; n],
            vs: vec![0.0; n],
            ak: vec![0.0; n],
            rhs: vec![0.0; n],
            mlu: Lu::new(n),
            mlu_cached: false,
            matrices_cached: false,
            lu_cached_for: None,
            matrices_at: None,
            keep_per_time: false,
        }
    }

    /// Reuse the matrices of a time-varying system when they are asked for
    /// at the same time (bits) again, e.g. the re-solve of q̈ for a new held
    /// input at the time the previous step ended: the caller promises that
    /// the system's matrices are a function of t only until the next
    /// [`GenAlpha::reset_cache`] (the force may change).
    pub fn keep_matrices_per_time(mut self) -> Self {
        self.keep_per_time = true;
        self
    }

    pub fn params(&self) -> GenAlphaParams {
        self.params
    }

    /// Forget cached matrices/factorisations (call when the system changes).
    pub fn reset_cache(&mut self) {
        self.matrices_cached = false;
        self.mlu_cached = false;
        self.lu_cached_for = None;
        self.matrices_at = None;
    }

    fn load_matrices<S: SecondOrderSystem + ?Sized>(&mut self, sys: &S, t: f64) {
        if sys.time_invariant() {
            if !self.matrices_cached {
                sys.matrices(t, &mut self.m, &mut self.c, &mut self.k);
                self.matrices_cached = true;
                self.lu_cached_for = None;
                self.mlu_cached = false;
            }
        } else if !(self.keep_per_time && self.matrices_at == Some(t.to_bits())) {
            sys.matrices(t, &mut self.m, &mut self.c, &mut self.k);
            self.lu_cached_for = None;
            self.mlu_cached = false;
            self.matrices_at = self.keep_per_time.then_some(t.to_bits());
        }
    }

    /// Consistent start: solve M(t) q̈ = f(t) − C(t) q̇ − K(t) q at
    /// `state.t` for q̈ and set a = q̈. q and q̇ are taken as given.
    pub fn initialize<S: SecondOrderSystem + ?Sized>(
        &mut self,
        sys: &S,
        state: &mut GenAlphaState,
    ) -> Result<(), StepFailure> {
        self.solve_acceleration(sys, state)?;
        state.qdd.copy_from_slice(&self.rhs);
        state.a.copy_from_slice(&self.rhs);
        Ok(())
    }

    /// Restart after a jump of the load at `state.t` (e.g. a new held input):
    /// re-solve q̈ from the equation of motion and shift a by the same change,
    /// a ← a + (q̈_new − q̈_old), which keeps the method's history a − q̈.
    /// Without a jump this changes q̈ and a by round-off only. Does not
    /// allocate.
    pub fn reaccelerate<S: SecondOrderSystem + ?Sized>(
        &mut self,
        sys: &S,
        state: &mut GenAlphaState,
    ) -> Result<(), StepFailure> {
        self.solve_acceleration(sys, state)?;
        for i in 0..self.n {
            let new = self.rhs[i];
            state.a[i] += new - state.qdd[i];
            state.qdd[i] = new;
        }
        Ok(())
    }

    /// `rhs` ← M⁻¹ (f − C q̇ − K q) at `state.t`.
    fn solve_acceleration<S: SecondOrderSystem + ?Sized>(
        &mut self,
        sys: &S,
        state: &GenAlphaState,
    ) -> Result<(), StepFailure> {
        let n = self.n;
        let t = state.t;
        self.load_matrices(sys, t);
        sys.force(t, &mut self.f);
        for ((rhs, &f), (c_row, k_row)) in self.rhs.iter_mut().zip(&self.f).zip(
            self.c
                .chunks_exact(n.max(1))
                .zip(self.k.chunks_exact(n.max(1))),
        ) {
            *rhs = f - dot(c_row, &state.qd) - dot(k_row, &state.q);
        }
        if !self.mlu_cached {
            self.mlu
                .factor_with(&self.m, PivotTol::Absolute(0.0))
                .map_err(|_| StepFailure::Singular { time: t })?;
            self.mlu_cached = sys.time_invariant();
        }
        self.mlu.solve(&mut self.rhs);
        Ok(())
    }

    /// One step from `state.t` to exactly `t_next` (h = t_next − state.t > 0).
    /// Does not allocate. On error `state` is unchanged. The caller checks the
    /// result for finiteness ([`GenAlphaState::is_finite`]).
    pub fn step<S: SecondOrderSystem + ?Sized>(
        &mut self,
        sys: &S,
        state: &mut GenAlphaState,
        t_next: f64,
    ) -> Result<(), StepFailure> {
        self.step_h(sys, state, t_next - state.t, t_next)
    }

    /// [`GenAlpha::step`] with the step size `h` given separately from the
    /// time `t_next` the new state is at (they must agree up to rounding;
    /// equal sub-steps then share one cached factorisation of a
    /// time-invariant system). Does not allocate.
    pub fn step_h<S: SecondOrderSystem + ?Sized>(
        &mut self,
        sys: &S,
        state: &mut GenAlphaState,
        h: f64,
        t_next: f64,
    ) -> Result<(), StepFailure> {
        let n = self.n;
        if !(h > 0.0 && h.is_finite()) {
            return Err(StepFailure::BadStep { h });
        }
        let GenAlphaParams {
            alpha_m,
            alpha_f,
            beta,
            gamma,
        } = self.params;
        let ratio = (1.0 - alpha_f) / (1.0 - alpha_m);
        let cb = h * h * beta * ratio;
        let cg = h * gamma * ratio;
        // (iterators instead of indices: no bounds checks, the same
        // operations per entry)
        for ((ak, (qs, vs)), ((&q, &qd), (&qdd, &a))) in self
            .ak
            .iter_mut()
            .zip(self.qs.iter_mut().zip(self.vs.iter_mut()))
            .zip(
                state
                    .q
                    .iter()
                    .zip(&state.qd)
                    .zip(state.qdd.iter().zip(&state.a)),
            )
        {
            let akv = (alpha_f * qdd - alpha_m * a) / (1.0 - alpha_m);
            *ak = akv;
            *qs = q + h * qd + h * h * (0.5 - beta) * a + h * h * beta * akv;
            *vs = qd + h * (1.0 - gamma) * a + h * gamma * akv;
        }
        self.load_matrices(sys, t_next);
        sys.force(t_next, &mut self.f);
        for ((rhs, &f), (c_row, k_row)) in self.rhs.iter_mut().zip(&self.f).zip(
            self.c
                .chunks_exact(n.max(1))
                .zip(self.k.chunks_exact(n.max(1))),
        ) {
            *rhs = f - dot(c_row, &self.vs) - dot(k_row, &self.qs);
        }
        let key = h.to_bits();
        if self.lu_cached_for != Some(key) {
            for ((s, &m), (&c, &k)) in self
                .s
                .iter_mut()
                .zip(&self.m)
                .zip(self.c.iter().zip(&self.k))
            {
                *s = m + cg * c + cb * k;
            }
            self.lu_cached_for = None;
            self.lu
                .factor_with(&self.s, PivotTol::Absolute(0.0))
                .map_err(|_| StepFailure::Singular { time: t_next })?;
            if sys.time_invariant() {
                self.lu_cached_for = Some(key);
            }
        }
        self.lu.solve(&mut self.rhs);
        for (((&x, (&qs, &vs)), &ak), ((q, qd), (qdd, a))) in self
            .rhs
            .iter()
            .zip(self.qs.iter().zip(&self.vs))
            .zip(&self.ak)
            .zip(
                state
                    .q
                    .iter_mut()
                    .zip(state.qd.iter_mut())
                    .zip(state.qdd.iter_mut().zip(state.a.iter_mut())),
            )
        {
            *q = qs + cb * x;
            *qd = vs + cg * x;
            *qdd = x;
            *a = ak + ratio * x;
        }
        state.t = t_next;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A system with closures for the coefficients (n = 1 or small).
    struct Fn<F: std::ops::Fn(f64) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>)> {
        n: usize,
        eval: F,
        invariant: bool,
    }

    impl<F: std::ops::Fn(f64) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>)> SecondOrderSystem for Fn<F> {
        fn dofs(&self) -> usize {
            self.n
        }
        fn matrices(&self, t: f64, m: &mut [f64], c: &mut [f64], k: &mut [f64]) {
            let (mm, cc, kk, _) = (self.eval)(t);
            m.copy_from_slice(&mm);
            c.copy_from_slice(&cc);
            k.copy_from_slice(&kk);
        }
        fn force(&self, t: f64, f: &mut [f64]) {
            f.copy_from_slice(&(self.eval)(t).3);
        }
        fn time_invariant(&self) -> bool {
            self.invariant
        }
    }

    fn integrate<S: SecondOrderSystem>(
        sys: &S,
        rho: f64,
        q0: &[f64],
        v0: &[f64],
        t_end: f64,
        steps: usize,
    ) -> GenAlphaState {
        let n = sys.dofs();
        let mut st = GenAlphaState::zeros(n);
        st.q.copy_from_slice(q0);
        st.qd.copy_from_slice(v0);
        let mut ga = GenAlpha::new(n, GenAlphaParams::from_rho_inf(rho).unwrap());
        ga.initialize(sys, &mut st).unwrap();
        for j in 1..=steps {
            ga.step(sys, &mut st, t_end * j as f64 / steps as f64)
                .unwrap();
        }
        st
    }

    fn slope(hs: &[f64], errs: &[f64]) -> f64 {
        // least-squares slope of log err vs log h
        let x: Vec<f64> = hs.iter().map(|h| h.ln()).collect();
        let y: Vec<f64> = errs.iter().map(|e| e.ln()).collect();
        let nx = x.len() as f64;
        let mx = x.iter().sum::<f64>() / nx;
        let my = y.iter().sum::<f64>() / nx;
        let sxy: f64 = x.iter().zip(&y).map(|(a, b)| (a - mx) * (b - my)).sum();
        let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
        sxy / sxx
    }

    #[test]
    fn parameters_match_trapezoidal_and_chung_hulbert_limits() {
        let p = GenAlphaParams::from_rho_inf(1.0).unwrap();
        assert_eq!(
            (p.alpha_m, p.alpha_f, p.beta, p.gamma),
            (0.5, 0.5, 0.25, 0.5)
        );
        let p = GenAlphaParams::from_rho_inf(0.0).unwrap();
        assert_eq!(
            (p.alpha_m, p.alpha_f, p.beta, p.gamma),
            (-1.0, 0.0, 1.0, 1.5)
        );
        assert!(GenAlphaParams::from_rho_inf(1.5).is_err());
        assert!(GenAlphaParams::from_rho_inf(f64::NAN).is_err());
    }

    #[test]
    fn constant_acceleration_is_integrated_exactly() {
        // M q̈ = f with constant f: q = q0 + v0 t + ½ M⁻¹ f t²
        let sys = Fn {
            n: 2,
            eval: |_t| {
                (
                    vec![2.0, 1.0, 1.0, 3.0],
                    vec![0.0; 4],
                    vec![0.0; 4],
                    vec![1.0, -2.0],
                )
            },
            invariant: false,
        };
        // M⁻¹ f = [1, -2] / det(5) * [[3, -1], [-1, 2]] -> [(3+2)/5, (-1-4)/5] = [1, -1]
        let acc = [1.0, -1.0];
        for rho in [0.0, 0.3, 0.7, 1.0] {
            let t_end = 3.7;
            let st = integrate(&sys, rho, &[0.5, -0.25], &[1.5, 2.0], t_end, 37);
            for i in 0..2 {
                let q0 = [0.5, -0.25][i];
                let v0 = [1.5, 2.0][i];
                let q = q0 + v0 * t_end + 0.5 * acc[i] * t_end * t_end;
                let v = v0 + acc[i] * t_end;
                assert!(
                    (st.q[i] - q).abs() < 1e-13 * q.abs().max(1.0),
                    "rho {rho}: {} vs {q}",
                    st.q[i]
                );
                assert!((st.qd[i] - v).abs() < 1e-13 * v.abs().max(1.0));
                assert!((st.qdd[i] - acc[i]).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn undamped_oscillator_converges_at_second_order_for_every_rho() {
        // q̈ + ω² q = 0, q(0) = 1, q̇(0) = 0: q = cos ω t.
        let w = 3.0;
        let sys = Fn {
            n: 1,
            eval: move |_t| (vec![1.0], vec![0.0], vec![w * w], vec![0.0]),
            invariant: true,
        };
        let t_end = 2.0;
        for rho in [0.0, 0.5, 0.8, 1.0] {
            let mut hs = Vec::new();
            let mut errs = Vec::new();
            for k in 0..4 {
                let steps = 100 << k;
                let st = integrate(&sys, rho, &[1.0], &[0.0], t_end, steps);
                let err = (st.q[0] - (w * t_end).cos()).abs()
                    + (st.qd[0] + w * (w * t_end).sin()).abs() / w;
                hs.push(t_end / steps as f64);
                errs.push(err);
            }
            let p = slope(&hs, &errs);
            assert!(
                (p - 2.0).abs() < 0.1,
                "rho {rho}: order {p}, errors {errs:?}"
            );
        }
    }

    /// Classical RK4 on the first-order form: an independent reference.
    fn rk4_reference(
        eval: impl std::ops::Fn(f64) -> (f64, f64, f64, f64),
        t_end: f64,
        steps: usize,
    ) -> (f64, f64) {
        let rhs = |t: f64, q: f64, v: f64| {
            let (m, c, k, f) = eval(t);
            (v, (f - c * v - k * q) / m)
        };
        let h = t_end / steps as f64;
        let (mut q, mut v) = (0.2, -0.1);
        for j in 0..steps {
            let t = j as f64 * h;
            let k1 = rhs(t, q, v);
            let k2 = rhs(t + h / 2.0, q + h / 2.0 * k1.0, v + h / 2.0 * k1.1);
            let k3 = rhs(t + h / 2.0, q + h / 2.0 * k2.0, v + h / 2.0 * k2.1);
            let k4 = rhs(t + h, q + h * k3.0, v + h * k3.1);
            q += h / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
            v += h / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
        }
        (q, v)
    }

    #[test]
    fn time_varying_system_converges_at_second_order() {
        let coef = |t: f64| {
            (
                1.0 + 0.5 * t.sin(),
                0.1 + 0.05 * t,
                4.0 + (2.0 * t).cos(),
                (1.5 * t).sin(),
            )
        };
        let sys = Fn {
            n: 1,
            eval: move |t| {
                let (m, c, k, f) = coef(t);
                (vec![m], vec![c], vec![k], vec![f])
            },
            invariant: false,
        };
        let t_end = 3.0;
        let (q_ref, v_ref) = rk4_reference(coef, t_end, 200_000);
        for rho in [0.0, 0.6, 1.0] {
            let mut hs = Vec::new();
            let mut errs = Vec::new();
            for k in 0..4 {
                let steps = 60 << k;
                let st = integrate(&sys, rho, &[0.2], &[-0.1], t_end, steps);
                hs.push(t_end / steps as f64);
                errs.push((st.q[0] - q_ref).abs() + (st.qd[0] - v_ref).abs());
            }
            let p = slope(&hs, &errs);
            assert!(
                (p - 2.0).abs() < 0.15,
                "rho {rho}: order {p}, errors {errs:?}"
            );
        }
    }

    #[test]
    fn stiff_oscillator_stays_bounded_and_is_damped_by_rho_inf_per_step() {
        // ω h = 1e4. Trapezoidal (ρ∞ = 1) conserves the energy
        // ½ q̇² + ½ ω² q²; ρ∞ < 1 shrinks the state by ρ∞ per step (the
        // spectral radius at infinity). The displacement never exceeds the
        // initial amplitude; the velocity of ρ∞ < 1 overshoots in the first
        // steps after the start (a known property of generalised-α), then
        // decays, so the energy after 100 steps is below the initial one.
        let w = 1e4;
        let sys = Fn {
            n: 1,
            eval: move |_t| (vec![1.0], vec![0.0], vec![w * w], vec![0.0]),
            invariant: true,
        };
        let energy = |s: &GenAlphaState| 0.5 * s.qd[0] * s.qd[0] + 0.5 * w * w * s.q[0] * s.q[0];
        for rho in [0.0, 0.5, 0.8, 1.0] {
            let mut st = GenAlphaState::zeros(1);
            st.q[0] = 1.0;
            st.qd[0] = 0.3 * w;
            let amplitude = (1.0f64 + 0.09).sqrt();
            let mut ga = GenAlpha::new(1, GenAlphaParams::from_rho_inf(rho).unwrap());
            ga.initialize(&sys, &mut st).unwrap();
            let e0 = energy(&st);
            let mut norms = Vec::new();
            for j in 1..=400 {
                ga.step(&sys, &mut st, j as f64).unwrap();
                assert!(
                    st.q[0].abs() <= amplitude * (1.0 + 1e-12),
                    "rho {rho}: |q| = {} at step {j}",
                    st.q[0]
                );
                // first-order velocity overshoot: energy below (ω h)² E0
                assert!(
                    energy(&st) <= 1e8 * e0,
                    "rho {rho}: energy {} at step {j}",
                    energy(&st)
                );
                if j >= 100 && rho < 1.0 {
                    assert!(
                        energy(&st) < e0,
                        "rho {rho}: energy {} > {e0} at step {j}",
                        energy(&st)
                    );
                }
                norms.push(
                    st.q[0].abs() * w + st.qd[0].abs() + st.qdd[0].abs() / w + st.a[0].abs() / w,
                );
            }
            if rho == 1.0 {
                // conserved up to round-off, which is amplified by (ω h)² ε per step
                assert!(
                    (energy(&st) - e0).abs() < 1e-6 * e0,
                    "{} vs {e0}",
                    energy(&st)
                );
            } else if rho > 0.0 {
                let measured = (norms[399] / norms[199]).powf(1.0 / 200.0);
                assert!(
                    (measured - rho).abs() < 0.02,
                    "rho {rho}: measured {measured}"
                );
            } else {
                assert!(
                    norms[10] < 1e-12 * norms[0],
                    "rho 0 must annihilate: {norms:?}"
                );
            }
        }
    }

    #[test]
    fn a_system_without_dofs_initialises_reaccelerates_and_steps() {
        struct Empty;
        impl SecondOrderSystem for Empty {
            fn dofs(&self) -> usize {
                0
            }
            fn matrices(&self, _: f64, _: &mut [f64], _: &mut [f64], _: &mut [f64]) {}
            fn force(&self, _: f64, _: &mut [f64]) {}
        }
        let params = GenAlphaParams::from_rho_inf(0.9).unwrap();
        for mut g in [
            GenAlpha::new(0, params),
            GenAlpha::new(0, params).keep_matrices_per_time(),
        ] {
            let mut s = GenAlphaState::zeros(0);
            g.initialize(&Empty, &mut s).unwrap();
            g.reaccelerate(&Empty, &mut s).unwrap();
            g.step(&Empty, &mut s, 0.1).unwrap();
            assert_eq!(s.t, 0.1);
        }
    }

    #[test]
    fn lu_solves_a_pivoting_system_and_reports_singularity() {
        // needs a row swap: zero in the (0,0) position
        let a0 = [0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1.0];
        let x = [1.0, -2.0, 0.5];
        let mut b = [0.0; 3];
        for i in 0..3 {
            b[i] = (0..3).map(|j| a0[i * 3 + j] * x[j]).sum();
        }
        let mut lu = Lu::new(3);
        lu.factor_with(&a0, PivotTol::Absolute(0.0)).unwrap();
        lu.solve(&mut b);
        for i in 0..3 {
            assert!((b[i] - x[i]).abs() < 1e-15);
        }
        let s = [1.0, 2.0, 2.0, 4.0];
        assert_eq!(Lu::new(2).factor_with(&s, PivotTol::Absolute(0.0)), Err(1));
    }

    #[test]
    fn time_invariant_cache_gives_the_same_bits_as_refactorising() {
        let eval = |_t: f64| {
            (
                vec![1.0, 0.1, 0.1, 2.0],
                vec![0.2, 0.0, 0.0, 0.1],
                vec![5.0, -1.0, -1.0, 3.0],
                vec![1.0, 0.0],
            )
        };
        let a = integrate(
            &Fn {
                n: 2,
                eval,
                invariant: true,
            },
            0.7,
            &[0.1, 0.0],
            &[0.0, 0.0],
            1.0,
            50,
        );
        let b = integrate(
            &Fn {
                n: 2,
                eval,
                invariant: false,
            },
            0.7,
            &[0.1, 0.0],
            &[0.0, 0.0],
            1.0,
            50,
        );
        assert_eq!(a, b);
    }
}
