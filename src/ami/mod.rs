//! Adaptive Modal Integration (AMI): modal reduction of a linear time-varying
//! (LTV) model along a nominal trajectory (method.md §5, slides 11–14).
//!
//! The input is the LTV model of the perturbation method on a time grid t_k,
//!
//! ```text
//!   M0(t) δq̈ + C0(t) δq̇ + K0(t) δq = r(t),   r(t) = B(t) u + s(t) [+ load(t)]
//! ```
//!
//! stored as a checked [`LtvData`] (M0, C0, K0 incl. Kp/G0/N0, B, s, Cy, y0,
//! q0, q̇0; linear interpolation in t, clamped outside the grid), plus the
//! index set of the **modal** coordinates ([`AmiTables`]); M0, C0, K0 may
//! instead come from a [`GridMatrices`] source that forms them on demand
//! (the mechanism FMU: from the perturbation's linearisation tables, not
//! held twice). The pipeline:
//!
//! 1. [`modal::ModalTrack::analyse`] — at every grid time the constrained
//!    modes of the modal partition S: (K_S,SS − ω² M0,SS) φ = 0 with
//!    K_S = ½(K0 + K0ᵀ), mass-normalised (ΦᵀM0Φ = I), tracked from t_k to
//!    t_{k+1} by mass-weighted MAC with sign continuity; crossings and poor
//!    matches are reported as [`modal::TrackEvent`]s; Φ̇, Φ̈ by second-order
//!    finite differences of the tracked Φ on the grid.
//! 2. [`reduced::ReducedModel::build`] — the basis T(t) = [I_P 0; 0 Φ(t)]
//!    (physical DOFs P = complement of S kept as they are, n modes on S),
//!    δq = T z, and the modal LTV on the grid:
//!    M̂ = TᵀM0T, Ĉ = TᵀC0T + 2TᵀM0Ṫ, K̂ = TᵀK0T + TᵀC0Ṫ + TᵀM0T̈,
//!    σ̂ = Tᵀr; `frozen` uses T(t0) and Ṫ = T̈ = 0.
//! 3. [`mam::MamOperator::build`] (MAM only) — the mode-acceleration
//!    output as a linear map of (r, z, ż, z̈) formed at every grid point.
//! 4. [`stepper::AmiIntegrator`] — generalised-α on the modal LTV
//!    ([`crate::integrator`]), with MDM, MAM or excitation-corrected output of δq.
//!
//! Speed: `cargo run --release --example bench_ami` (30 DOFs).
//!
//! Choice of the modal set (documented decision):
//! - **Joints prescribed** (δe ≡ 0): give tables of the flexible DOFs ε only
//!   and `modal` = all DOFs.
//! - **Kp inside the plant** (joint stiffness Kp > 0 in K0): `modal` = all
//!   DOFs; the modes are the "modified rigid-link modes" plus the flexible
//!   ones of slides 13 and 20 (full-q reduction, K_S incl. Kp). The `ami`
//!   fidelity's `modeCorrection = acceleration` then augments the n modes
//!   with the load-dependent Ritz vectors of the actuator inputs,
//!   (K_S⁻¹ M0)^j K_S⁻¹ B_a, j = 0, 1, 2 ([`modal::ModalTrack::augmented`]
//!   with Krylov depth 3, [`crate::mechanism::ami::StaticShapes`]), and
//!   outputs δq by [`Correction::Excitation`]: the truncated modes' response
//!   to δu is integrated instead of MAM's direct feed-through δu → δe. The
//!   static vectors alone (depth 1) are not enough: they put the truncated
//!   joint compliance into one Ritz mode per actuator, which can land above
//!   the sampling rate, where a sampled derivative loop sees it as a
//!   feed-through (`examples/ami_mam_arm_eigen.rs`).
//! - **Joints free in the plant** (no Kp, K0,ee singular): `modal` = the ε
//!   DOFs; the joint DOFs stay physical, the modes are those with the joints
//!   locked, and the coupling enters through TᵀM0T (Φᵀ M0,εe …). MAM is then
//!   applied on the ε partition only (K0,εε is invertible, K0 is not).
//!
//! Static correction of the joint coupling (modal truncation augmentation,
//! [`modal::ModalTrack::augmented`]): with the joints physical, the truncated
//! joints-locked modes miss the quasi-static response of ε to the joint
//! accelerations (load −M0,εe δë), so the joint rows integrate with a wrong
//! high-frequency joint impedance: the joint-dominated modes of the reduced
//! model (joints free) land at frequencies set by the truncation (n = 3:
//! 559, 1151, 3032 rad/s; full model: 559, 1149, 2782, 3310, 6959 … rad/s).
//! MAM corrects only the output δq_ε, not what the joint equations see. On
//! the two-link closed loop (`examples/two_link_planar`, PID sampled at 1 ms,
//! Nyquist 3142 rad/s, no Kp) the loop around the plain modal model with
//! n = 3 or 4 modes is unstable (stopped as diverged by the validity bounds
//! of the perturbation, `tests/ami_two_link_closed_loop.rs`), while the full
//! model and n = 1, 2, ≥ 5 are stable. The remedy is to add to the n modes
//! one vector per joint DOF, ψ_p = K_S,εε⁻¹ M0,εp(t), M0-orthonormalised
//! against Φ(t) at every grid time (ψ(t) is smooth: no tracking needed) and
//! differentiated like Φ. The `ami` fidelity of the mechanism FMU does this
//! for `modeCorrection = acceleration` when the joints are physical (the
//! reduced model then has |P| + n + |P| coordinates; `modeCorrection =
//! displacement` keeps the plain modal basis): the loop is stable for every
//! n ≥ 1 and δe agrees with the perturbation fidelity to 0.0014 mrad (n = 1)
//! and 0.0005 mrad (n = 2…6), against a perturbation-vs-nonlinear gap of
//! 0.0063 mrad (`examples/ami_two_link_loop.rs`).
//!
//! Representation floor of the adaptive basis: between grid points the
//! reduced model interpolates the projections M̂, Ĉ, K̂ (formed exactly at
//! the grid times) linearly, and Φ̇, Φ̈ come from central differences, so
//! even with all modes the adaptive model equals the full one only up to
//! O(Δt²): on the two-link open loop (joints physical, 16 modes) 1.1e-6 m
//! of a 9e-5 m tip deviation at the 5 ms grid, 2.9e-7 m at 2.5 ms (ratio
//! 3.7), against 5e-17 m for the frozen basis (constant T: exact). On that
//! trajectory the joints-locked modes change little, so `frozen` is not
//! worse there: the difference is below this floor. With Kp inside the plant
//! (all DOFs modal, the modified rigid-link modes change with the
//! configuration) and on the one-link spin-up, frozen modes are measurably
//! worse (`tests/perturbation_ami.rs`).
//!
//! Held inputs: [`stepper::AmiIntegrator::step`] re-solves z̈ for the new
//! input at the start of every communication step (as [`crate::ltv`] does),
//! so the response to a zero-order-hold input is second-order accurate in
//! the step (`tests/perturbation_held_input.rs`). It steps through the
//! plant's one communication-step loop with rollback
//! ([`crate::plant::step`], shared with the mechanism FMU's other
//! fidelities).

pub mod mam;
pub mod modal;
pub mod reduced;
pub mod stepper;

use std::sync::Arc;

use crate::ltv::data::{GridPoint, LtvData, Table};

pub use modal::{ModalTrack, TrackEvent, TrackEventKind};
pub use reduced::{FullLtv, ReducedModel};
pub use stepper::AmiIntegrator;

/// An extra known load r_extra(t) added to B u + s: writes n values into the
/// slice. Contract: pure in t, must not allocate (it is called in the step).
pub type LoadFn = Arc<dyn Fn(f64, &mut [f64]) + Send + Sync>;

/// One of the n×n matrices of the LTV.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Matrix {
    /// M0
    Mass,
    /// C0
    Damping,
    /// K0
    Stiffness,
}

/// M0, C0, K0 on the grid from a source other than the tables of an
/// [`LtvData`], formed on demand from what the source holds (the `ami`
/// fidelity of the mechanism FMU: from the perturbation's linearisation
/// tables, [`crate::mechanism::ami::VariantMatrices`]), so that they are not
/// held twice. Read through [`AmiTables`] (which also interpolates them).
///
/// Contract: the matrices are n×n row-major ([`GridMatrices::dofs`]), one
/// per grid point of the data (or one for all: [`GridMatrices::points`] =
/// 1, constant in time); a grid point k beyond the last is clamped to it
/// (as [`Table::slice`]); every call gives the same values bit for bit. No
/// method allocates.
pub trait GridMatrices: Send + Sync {
    /// The DOFs n.
    fn dofs(&self) -> usize;
    /// The grid points held: 1 (constant in time) or the data's nt.
    fn points(&self) -> usize;
    /// M0 of grid point k (n×n), as stored.
    fn mass(&self, k: usize) -> &[f64];
    /// The matrix `which` of grid point k into `out` (n×n; for
    /// [`Matrix::Mass`] a copy of [`GridMatrices::mass`]).
    fn write(&self, which: Matrix, k: usize, out: &mut [f64]);
}

/// The LTV model to reduce: the tables on the grid, the modal index set and
/// an optional load callback.
///
/// Every AMI reader takes M0, C0, K0 through [`AmiTables::mass_at`],
/// [`AmiTables::matrix_at`], [`AmiTables::interpolate_into`] and
/// [`AmiTables::is_constant`]: from `matrices` when it is set (the
/// `mass`, `damping`, `stiffness` tables of `data` are then not read), else
/// from the tables of `data`.
#[derive(Clone)]
pub struct AmiTables {
    /// M0, C0, K0 (n×n; unless `matrices` holds them), B (n×m), s (n),
    /// Cy (p×n), y0, q0, q̇0 on the grid.
    pub data: Arc<LtvData>,
    /// DOF indices (into q, ascending, distinct) replaced by modes; the
    /// others are kept as physical coordinates.
    pub modal: Vec<usize>,
    /// Optional extra load r_extra(t) (length n).
    pub load: Option<LoadFn>,
    /// M0, C0, K0 from another source than the tables of `data`.
    pub matrices: Option<Arc<dyn GridMatrices>>,
}

impl std::fmt::Debug for AmiTables {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AmiTables")
            .field("n", &self.data.n)
            .field("nt", &self.data.t.len())
            .field("modal", &self.modal)
            .field("load", &self.load.is_some())
            .field("matrices", &self.matrices.is_some())
            .finish()
    }
}

impl AmiTables {
    /// The tables of `data` with the modal index set `modal`, no load
    /// callback, M0, C0, K0 from the tables of `data`.
    pub fn new(data: Arc<LtvData>, modal: Vec<usize>) -> Self {
        AmiTables {
            data,
            modal,
            load: None,
            matrices: None,
        }
    }

    /// Tables with every DOF modal and no load callback.
    pub fn all_modal(data: Arc<LtvData>) -> Self {
        let modal = (0..data.n).collect();
        AmiTables::new(data, modal)
    }

    /// Check the modal index set (ascending, distinct, < n, non-empty) and
    /// the shape of `matrices` (n DOFs, 1 or nt grid points).
    pub fn check(&self) -> Result<(), String> {
        let n = self.data.n;
        if self.modal.is_empty() {
            return Err("AMI: the modal index set is empty".into());
        }
        if let Some(w) = self.modal.windows(2).find(|w| w[1] <= w[0]) {
            return Err(format!(
                "AMI: modal index set not strictly ascending ({} then {})",
                w[0], w[1]
            ));
        }
        if let Some(&i) = self.modal.iter().find(|&&i| i >= n) {
            return Err(format!("AMI: modal index {i} is not a DOF (n = {n})"));
        }
        if let Some(m) = &self.matrices {
            let nt = self.data.t.len();
            if m.dofs() != n || (m.points() != 1 && m.points() != nt) {
                return Err(format!(
                    "AMI: the matrices have {} DOFs at {} grid points, the data {n} DOFs at {nt}",
                    m.dofs(),
                    m.points()
                ));
            }
        }
        Ok(())
    }

    /// M0 of grid point k (clamped to the last), n×n row-major.
    pub fn mass_at(&self, k: usize) -> &[f64] {
        match &self.matrices {
            Some(m) => m.mass(k),
            None => self.data.mass.slice(k),
        }
    }

    /// The matrix `which` of grid point k (clamped to the last), n×n
    /// row-major: as stored where it is (M0; every table of `data`), else
    /// formed in `buf` (length n²). No allocation.
    pub fn matrix_at<'a>(&'a self, which: Matrix, k: usize, buf: &'a mut [f64]) -> &'a [f64] {
        match (&self.matrices, which) {
            (_, Matrix::Mass) => self.mass_at(k),
            (Some(m), _) => {
                m.write(which, k, buf);
                buf
            }
            (None, Matrix::Damping) => self.data.damping.slice(k),
            (None, Matrix::Stiffness) => self.data.stiffness.slice(k),
        }
    }

    /// M0 interpolated at `at` into `out` (n×n), with the arithmetic of
    /// [`Table::interpolate_into`] on the grid matrices of
    /// [`AmiTables::mass_at`]. No allocation.
    pub fn mass_interpolated(&self, at: GridPoint, out: &mut [f64]) {
        let Some(m) = &self.matrices else {
            return self.data.mass.interpolate_into(at, out);
        };
        let i = at.i;
        if m.points() == 1 || at.w == 0.0 {
            return out.copy_from_slice(m.mass(i));
        }
        crate::ltv::data::lerp_slices(out, m.mass(i), m.mass(i + 1), at.w);
    }

    /// The matrix `which` interpolated at `at` into `out` (n×n), with the
    /// arithmetic of [`Table::interpolate_into`] on the grid matrices of
    /// [`AmiTables::matrix_at`]: grid point i where w = 0 or the matrix is
    /// constant, else x + w·(y − x) entry by entry for x, y the matrices of
    /// grid points i and i + 1 (clamped). `scratch` (n²) is overwritten
    /// where C0 or K0 are formed (it holds y), not read; M0 does not use it
    /// ([`AmiTables::mass_interpolated`]). No allocation.
    pub fn interpolate_into(
        &self,
        which: Matrix,
        at: GridPoint,
        out: &mut [f64],
        scratch: &mut [f64],
    ) {
        let d = &*self.data;
        let m = match (&self.matrices, which) {
            (_, Matrix::Mass) => return self.mass_interpolated(at, out),
            (Some(m), _) => m,
            (None, Matrix::Damping) => return d.damping.interpolate_into(at, out),
            (None, Matrix::Stiffness) => return d.stiffness.interpolate_into(at, out),
        };
        m.write(which, at.i, out);
        if m.points() == 1 || at.w == 0.0 {
            return;
        }
        // x in `out`, y in `scratch`: out = x + w·(y − x)
        m.write(which, at.i + 1, scratch);
        for (o, &y) in out.iter_mut().zip(&*scratch) {
            *o += at.w * (y - *o);
        }
    }

    /// True if the matrix `which` does not depend on time.
    pub fn is_constant(&self, which: Matrix) -> bool {
        let d = &*self.data;
        match (&self.matrices, which) {
            (Some(m), _) => m.points() == 1,
            (None, Matrix::Mass) => d.mass.is_constant(),
            (None, Matrix::Damping) => d.damping.is_constant(),
            (None, Matrix::Stiffness) => d.stiffness.is_constant(),
        }
    }

    /// True if M0, C0, K0 do not depend on time.
    pub fn matrices_constant(&self) -> bool {
        [Matrix::Mass, Matrix::Damping, Matrix::Stiffness]
            .into_iter()
            .all(|x| self.is_constant(x))
    }

    /// The same tables with M0, C0, K0 copied into the tables of the data
    /// (one slice per grid point of `matrices`; `matrices` = None), e.g. to
    /// export them or to check a source against the tables. Allocates
    /// 3 n² values per grid point; without `matrices` a clone.
    pub fn materialized(&self) -> AmiTables {
        let Some(m) = &self.matrices else {
            return self.clone();
        };
        let n = self.data.n;
        let slices = m.points();
        let table = |which: Matrix| {
            let mut data = vec![0.0; slices * n * n];
            for (k, out) in data.chunks_exact_mut((n * n).max(1)).enumerate() {
                m.write(which, k, out);
            }
            Table {
                slices,
                len: n * n,
                data,
            }
        };
        let data = LtvData {
            mass: table(Matrix::Mass),
            damping: table(Matrix::Damping),
            stiffness: table(Matrix::Stiffness),
            ..(*self.data).clone()
        };
        AmiTables {
            data: Arc::new(data),
            matrices: None,
            ..self.clone()
        }
    }

    /// The physical (non-modal) DOFs, ascending.
    pub fn physical(&self) -> Vec<usize> {
        (0..self.data.n)
            .filter(|i| self.modal.binary_search(i).is_err())
            .collect()
    }

    /// Modal analysis along the grid with the default MAC threshold
    /// ([`modal::DEFAULT_MAC_THRESHOLD`]).
    pub fn analyse(&self) -> Result<ModalTrack, String> {
        ModalTrack::analyse(self, modal::DEFAULT_MAC_THRESHOLD)
    }

    /// r(t) = B(t) u + s(t) + load(t) into `r` (length n). No allocation.
    pub fn load_into(&self, t: f64, u: &[f64], r: &mut [f64]) {
        let d = &*self.data;
        let at = d.locate(t);
        match &self.load {
            Some(f) => f(t, r),
            None => r.fill(0.0),
        }
        for (i, ri) in r.iter_mut().enumerate() {
            if let Some(s) = &d.excitation {
                *ri += s.value(at, i);
            }
            for (j, &uj) in u.iter().enumerate() {
                *ri += d.input.value(at, i * d.m + j) * uj;
            }
        }
    }
}

/// How δq is recovered from the modal solution (slide 14).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Correction {
    /// Mode-displacement method: δq = T z.
    Displacement,
    /// Mode-acceleration method on the modal partition S:
    /// δq_S = K0,SS⁻¹ (r_S − (M0 δq̈ + C0 δq̇)_S − K0,SP δq_P) with the MDM
    /// δq, δq̇, δq̈; δq_P (physical DOFs) as integrated.
    Acceleration,
    /// Static correction of the truncated modes for the known excitation
    /// only: δq_S = (T z)_S + C̃ (s_S + load_S − K0,SP δq_P) with
    /// C̃ = K0,SS⁻¹ − Φ_S (Φ_Sᵀ K0,SS Φ_S)⁻¹ Φ_Sᵀ; the inputs u reach δq
    /// through the retained modes only (no direct feed-through u → δq;
    /// [`mam`] module doc).
    Excitation,
}

/// The variant of an AMI integration, as data.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AmiConfig {
    /// Number of modes n (1 ≤ n ≤ |S|), the lowest ones at t0, tracked.
    pub modes: usize,
    pub correction: Correction,
    /// Modes of the initial configuration only, Ṫ = T̈ = 0.
    pub frozen: bool,
    /// Generalised-α parameters of the modal integration.
    pub params: crate::integrator::GenAlphaParams,
}
