//! The mode-acceleration output as a precomputed linear operator on the
//! grid, so that an output costs O(|S|·(|S| + 3r)) instead of an |S|×|S| LU.
//!
//! With δq = T z, δq̇ = T ż + Ṫ z, δq̈ = T z̈ + 2Ṫ ż + T̈ z, slide 14's MAM on
//! the modal partition S (physical DOFs P kept as δq_P = z_P) is
//!
//! ```text
//!   δq_S = G r_S + A_z z + A_ż ż + A_z̈ z̈,     G = K0,SS⁻¹,
//!   A_z̈ = −G (M0 T)_S,  A_ż = −G (2 M0 Ṫ + C0 T)_S,
//!   A_z = −G (M0 T̈ + C0 Ṫ)_S − G K0,SP T_P
//! ```
//!
//! G, A = [A_z A_ż A_z̈], G B_S and G s_S are formed exactly at every grid
//! point and interpolated linearly in t (like every other table): exact for
//! a time-invariant system and at the grid points, O(Δt²) between them.
//!
//! **Excitation-only variant** ([`Correction::Excitation`]): the static
//! correction form applied to the known excitation only,
//!
//! ```text
//!   δq_S = (T z)_S + C̃ (s_S + load_S − K0,SP (T z)_P),
//!   C̃ = G − Φ_S (Φ_Sᵀ K0,SS Φ_S)⁻¹ Φ_Sᵀ,
//! ```
//!
//! Φ_S the rows on S of the modal columns of T: the quasi-static response
//! of the truncated modes to the tabulated excitation s(t) (the nominal
//! σεm0(t): gravity and inertia loads, far below the truncated frequencies)
//! and to the physical DOFs, added to the MDM δq. The inputs u reach δq
//! through the retained modes only, so there is no direct feed-through
//! u → δq (MAM has one: (G B_S + A_z̈ M̂⁻¹ B̂) u at fixed (z, ż), which in a
//! sampled loop with a backward-difference derivative can be a loop gain
//! above one), and no Ṫ, T̈ enter the output (MAM's A_z, A_ż do: large where
//! near-degenerate modes rotate). What is lost is the truncated modes'
//! quasi-static response to u, C̃ B_S u, and MAM's quasi-static response of
//! the truncated modes to the retained modes' inertia and damping forces.
//! In the tables: A_z = T_S − C̃ K0,SP T_P (A_ż = A_z̈ = 0 are not stored:
//! `state_cols` = r), the input map 0, the excitation map C̃ s_S and, only
//! when the tables have a load callback or the operator has one slice (M0,
//! C0, K0 and the basis constant), `compliance` = C̃. Otherwise C̃ is never
//! formed: per grid point C̃ v = K0,SS⁻¹ v − Φ_S (Φ_Sᵀ K0,SS
//! Φ_S)⁻¹ Φ_Sᵀ v is applied to the |P| nonzero columns v of K0,SP T_P and to
//! s_S (|P| + 1 solves with the LU of K0,SS instead of |S|).
//!
//! Joints in S (Kp inside the plant, the modes are the closed-loop ones): C̃
//! keeps its joint rows. (C̃ s)_J is the truncated modes' quasi-static joint
//! rotation under s against the Kp springs (s vanishes on the joints; the
//! joint rows of K0 couple them to the deflection), which the plant has
//! once its joints are free and the retained modes, the three
//! joint-dominated closed-loop modes and the lowest flexible ones, do not
//! carry: s is nearly orthogonal to them. So the correction does not leave
//! the joints to the retained modes (e.g. C̃ formed with the joints locked,
//! K0,FF⁻¹ − Ψ (Ψᵀ K0,FF Ψ)⁻¹ Ψᵀ, Ψ = the retained modes with Φ_J = 0, or
//! its joint rows zeroed): that removes exactly this response, and the
//! closed loop's joint error falls back to MDM's. Where the joints are held,
//! the held static start ([`crate::ami::AmiIntegrator::initialize_static`])
//! holds the reconstructed rows, (A_z z0 + C̃ s_S)_J = 0: the retained modes
//! start displaced by −(C̃ s)_J and release it dynamically when the joints
//! are let go, as the full model's joints do.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use super::reduced::{modal_columns_transposed, ReducedModel};
use super::{AmiTables, Correction, Matrix};
use crate::engine::dense::{axpy, dot, Lu, PivotTol, SMALL_MAX};
use crate::ltv::data::{GridPoint, Table};

/// The MAM operator of one [`ReducedModel`].
#[derive(Clone, Debug, PartialEq)]
pub struct MamOperator {
    /// |S|, r, inputs m.
    pub ns: usize,
    pub r: usize,
    pub m: usize,
    /// G = K0,SS⁻¹ (|S|×|S|); C̃ for [`Correction::Excitation`], and then
    /// only if the tables have a load callback (the one reader: the load
    /// term of [`MamOperator::apply`]) or the operator has one slice (M0,
    /// C0, K0 and the basis constant: C̃ then serves a tabulated s).
    pub compliance: Option<Table>,
    /// [A_z A_ż A_z̈] (|S|×3r), or A_z (|S|×r) for
    /// [`Correction::Excitation`]: `state_cols` columns per row.
    pub state_map: Table,
    pub state_cols: usize,
    /// G B_S (|S|×m); 0 for [`Correction::Excitation`] (one slice).
    pub input: Table,
    /// G s_S (|S|), if the tables have s.
    pub excitation: Option<Table>,
}

/// The workspace of one chunk of grid points in [`MamOperator::build_for`].
/// Products are formed transposed (row j of (X T)_Sᵀ = Σ_l T_lj times
/// column l of X on the rows S, contiguous in `xt`), so that the inner loops
/// run over |S| and every exact zero of T is skipped.
struct Work {
    /// K0,SS (|S|×|S|), its LU and the identity (the right-hand sides of G).
    kss: Vec<f64>,
    lu: Lu<f64>,
    gt: Vec<f64>,
    /// T, Ṫ, T̈ of the grid point (n×r, [`ReducedModel::basis_slice_into`]).
    tb: [Vec<f64>; 3],
    /// The rows S of K0, M0, C0 transposed (n×|S|: `kt[l·|S| + i]` = K0[s_i, l]).
    kt: Vec<f64>,
    mt: Vec<f64>,
    ct: Vec<f64>,
    /// −[R_z R_ż R_z̈]ᵀ (3r×|S|), then Aᵀ; Acceleration only.
    rt: Vec<f64>,
    /// (K0,SP T_P)ᵀ (r×|S|).
    kpt: Vec<f64>,
    /// Excitation only: Φ_Sᵀ and (K0,SS Φ_S)ᵀ (nφ×|S|), Φ_Sᵀ K0,SS Φ_S
    /// (nφ×nφ) and its LU, (Φ_Sᵀ K0,SS Φ_S)⁻¹ Φ_Sᵀ (nφ×|S|; with a load
    /// callback), a vector of S and one of the modes.
    phit: Vec<f64>,
    kphit: Vec<f64>,
    khat: Vec<f64>,
    lu_hat: Lu<f64>,
    w: Vec<f64>,
    v: Vec<f64>,
    y: Vec<f64>,
    /// K0 or C0 of the grid point where it is formed
    /// ([`AmiTables::matrix_at`], n×n).
    full: Vec<f64>,
}

impl MamOperator {
    /// Form the operator of [`Correction::Acceleration`] on the grid. Error
    /// if K0,SS is singular at a grid point (with its time).
    pub fn build(tables: &AmiTables, model: &ReducedModel) -> Result<MamOperator, String> {
        Self::build_for(tables, model, Correction::Acceleration)
    }

    /// Form the operator of `correction` (`Acceleration` or `Excitation`;
    /// `Displacement` is treated as `Acceleration`) on the grid. Errors: a
    /// singular K0,SS or, for `Excitation`, a singular Φ_Sᵀ K0,SS Φ_S at a
    /// grid point (an exactly zero or non-finite pivot of its LU).
    ///
    /// Per grid point: one LU with partial pivoting of K0,SS (as it is, not
    /// symmetrised: K0 holds the unsymmetric geometric and convective
    /// terms), used for every solve: G = K0,SS⁻¹ (a table, for G B_S and the
    /// callback load of [`MamOperator::apply`]) by solving for the identity
    /// (for `Excitation` only with a load callback or one slice: module
    /// doc), and
    /// A = −K0,SS⁻¹ [R_z R_ż R_z̈] by solving for the 3r columns. The
    /// products with T, Ṫ, T̈ skip their exact zeros (the rows on P of T are
    /// identity columns, those of Ṫ, T̈ vanish) and the zero columns of
    /// K0,SP T_P.
    pub fn build_for(
        tables: &AmiTables,
        model: &ReducedModel,
        correction: Correction,
    ) -> Result<MamOperator, String> {
        let inputs_corrected = correction != Correction::Excitation;
        let d = &*tables.data;
        let (n, r, m_in) = (d.n, model.r, d.m);
        let (modal, phys) = (&model.modal, &model.phys);
        let ns = modal.len();
        let np = phys.len();
        let nphi = r - np;
        let nt = d.t.len();
        let basis_const = model.phi.is_constant();
        let nk = if basis_const && tables.matrices_constant() {
            1
        } else {
            nt
        };
        let all: Vec<usize> = (0..n).collect();
        // G (C̃) is formed where something reads it; the excitation
        // correction's state map holds A_z only, and its excitation map is
        // formed with the operator
        // (one grid point for constant matrices: G then serves a tabulated s)
        let keep_g = inputs_corrected || tables.load.is_some() || nk == 1;
        let g_len = if keep_g { ns * ns } else { 0 };
        let sc = if inputs_corrected { 3 * r } else { r };
        let e_len = if !keep_g && d.excitation.is_some() {
            ns
        } else {
            0
        };
        let init = || Work {
            tb: std::array::from_fn(|_| vec![0.0; n * r]),
            kss: vec![0.0; ns * ns],
            lu: Lu::new(ns),
            gt: vec![0.0; ns * ns],
            kt: vec![0.0; n * ns],
            mt: vec![0.0; n * ns],
            ct: vec![0.0; n * ns],
            rt: vec![0.0; 3 * r * ns],
            kpt: vec![0.0; r * ns],
            phit: vec![0.0; nphi * ns],
            kphit: vec![0.0; nphi * ns],
            khat: vec![0.0; nphi * nphi],
            lu_hat: Lu::new(nphi),
            w: vec![0.0; nphi * ns],
            v: vec![0.0; ns],
            y: vec![0.0; nphi],
            full: vec![0.0; n * n],
        };
        // the grid points are independent: on the available cores, the
        // same bit for bit, into the tables
        let (mut g_all, mut a_all, mut e_all) = (
            vec![0.0; nk * g_len],
            vec![0.0; nk * ns * sc],
            vec![0.0; nk * e_len],
        );
        crate::parallel::fill_chunks(
            nk,
            crate::parallel::default_threads(),
            [&mut g_all, &mut a_all, &mut e_all],
            [g_len, ns * sc, e_len],
            init,
            |w, k, [g, a, e]| -> Result<(), String> {
                let kf = tables.matrix_at(Matrix::Stiffness, k, &mut w.full);
                for (i, &a) in modal.iter().enumerate() {
                    for (j, &b) in modal.iter().enumerate() {
                        w.kss[i * ns + j] = kf[a * n + b];
                    }
                }
                w.lu.factor_with(&w.kss, PivotTol::Absolute(0.0))
                    .map_err(|_| {
                        format!(
                            "AMI mode acceleration: K0 on the modal DOFs is singular at t = {} s",
                            d.t[k]
                        )
                    })?;
                // G = K0,SS⁻¹ from the factors
                if keep_g {
                    w.gt.fill(0.0);
                    for c in 0..ns {
                        w.gt[c * ns + c] = 1.0;
                    }
                    solve_transposed(&w.lu, &mut w.gt, ns, g);
                }
                let used = if inputs_corrected { 3 } else { 1 };
                for (v, b) in w.tb.iter_mut().enumerate().take(used) {
                    model.basis_slice_into(v, k, b);
                }
                let t0 = &w.tb[0];
                rows_transposed(kf, n, modal, &mut w.kt);
                w.kpt.fill(0.0);
                add_times_basis(&mut w.kpt, &w.kt, ns, t0, r, phys, 1.0);
                if inputs_corrected {
                    let (t1, t2) = (&w.tb[1], &w.tb[2]);
                    rows_transposed(tables.mass_at(k), n, modal, &mut w.mt);
                    let ck = tables.matrix_at(Matrix::Damping, k, &mut w.full);
                    rows_transposed(ck, n, modal, &mut w.ct);
                    // −[R_z R_ż R_z̈]ᵀ, R_z = (M0 T̈ + C0 Ṫ)_S + K0,SP T_P,
                    // R_ż = (2 M0 Ṫ + C0 T)_S, R_z̈ = (M0 T)_S
                    let (rz, rest) = w.rt.split_at_mut(r * ns);
                    let (rzd, rzdd) = rest.split_at_mut(r * ns);
                    for (o, &x) in rz.iter_mut().zip(&w.kpt) {
                        *o = -x;
                    }
                    add_times_basis(rz, &w.mt, ns, t2, r, &all, -1.0);
                    add_times_basis(rz, &w.ct, ns, t1, r, &all, -1.0);
                    rzd.fill(0.0);
                    add_times_basis(rzd, &w.mt, ns, t1, r, &all, -2.0);
                    add_times_basis(rzd, &w.ct, ns, t0, r, &all, -1.0);
                    rzdd.fill(0.0);
                    add_times_basis(rzdd, &w.mt, ns, t0, r, &all, -1.0);
                    // A = −K0,SS⁻¹ [R_z R_ż R_z̈]
                    solve_transposed(&w.lu, &mut w.rt, ns, a);
                } else {
                    let s = d.excitation.as_ref().map(|s| s.slice(k));
                    let phi = model.phi.slice(k);
                    excitation_point(w, g, a, e, s, phi, modal, r, np).map_err(|_| {
                        format!(
                            "AMI excitation correction: the modal stiffness is singular at t = {} s",
                            d.t[k]
                        )
                    })?;
                }
                Ok(())
            },
            || "an AMI mode-acceleration thread panicked".to_string(),
        )?;
        let compliance = keep_g.then(|| table(g_all, ns * ns));
        let g_at = |k: usize| {
            compliance
                .as_ref()
                .expect("G of the mode-acceleration method")
                .slice(k.min(nk - 1))
        };
        // (the excitation correction's input map is zero: one slice)
        let in_slices = if !inputs_corrected || (nk == 1 && d.input.is_constant()) {
            1
        } else {
            nt
        };
        let mut gb = vec![0.0; in_slices * ns * m_in];
        if inputs_corrected {
            for k in 0..in_slices {
                let (g, b) = (g_at(k), d.input.slice(k));
                let out = &mut gb[k * ns * m_in..(k + 1) * ns * m_in];
                for i in 0..ns {
                    let row = &mut out[i * m_in..(i + 1) * m_in];
                    for (l, &s) in modal.iter().enumerate() {
                        let gil = g[i * ns + l];
                        for (o, &bv) in row.iter_mut().zip(&b[s * m_in..(s + 1) * m_in]) {
                            *o += gil * bv;
                        }
                    }
                }
            }
        }
        let excitation = d.excitation.as_ref().map(|s| {
            if e_len > 0 {
                // C̃ s_S, formed with the operator
                return table(std::mem::take(&mut e_all), ns);
            }
            let slices = if nk == 1 && s.is_constant() { 1 } else { nt };
            let mut v = Vec::with_capacity(slices * ns);
            for k in 0..slices {
                let (g, sk) = (g_at(k), s.slice(k));
                v.extend((0..ns).map(|i| {
                    let gi = &g[i * ns..(i + 1) * ns];
                    gi.iter().zip(modal).map(|(&x, &l)| x * sk[l]).sum::<f64>()
                }));
            }
            table(v, ns)
        });
        Ok(MamOperator {
            ns,
            r,
            m: m_in,
            compliance,
            state_map: table(a_all, ns * sc),
            state_cols: sc,
            input: table(gb, ns * m_in),
            excitation,
        })
    }

    /// δq_S at `at` from the modal state (z, ż, z̈), the held input `u` and
    /// the callback load on all n DOFs (`load`, if any) into `out` (length
    /// |S|, `modal` order). No allocation.
    #[allow(clippy::too_many_arguments)]
    pub fn apply(
        &self,
        at: GridPoint,
        modal: &[usize],
        z: &[f64],
        zd: &[f64],
        zdd: &[f64],
        u: &[f64],
        load: Option<&[f64]>,
        out: &mut [f64],
    ) {
        let (ns, r, m) = (self.ns, self.r, self.m);
        for i in 0..ns {
            let mut v = match &self.excitation {
                Some(s) => s.value(at, i),
                None => 0.0,
            };
            for (j, &uj) in u.iter().enumerate() {
                v += self.input.value(at, i * m + j) * uj;
            }
            // (a load needs C̃: formed when the tables have a callback,
            // and the load comes from their callback)
            debug_assert!(
                load.is_none() || self.compliance.is_some(),
                "a load on an operator built without a load callback"
            );
            if let (Some(l), Some(c)) = (load, &self.compliance) {
                for (j, &s) in modal.iter().enumerate() {
                    v += c.value(at, i * ns + j) * l[s];
                }
            }
            let row = i * self.state_cols;
            if self.state_cols == r {
                for j in 0..r {
                    v += self.state_map.value(at, row + j) * z[j];
                }
            } else {
                for j in 0..r {
                    v += self.state_map.value(at, row + j) * z[j]
                        + self.state_map.value(at, row + r + j) * zd[j]
                        + self.state_map.value(at, row + 2 * r + j) * zdd[j];
                }
            }
            out[i] = v;
        }
    }
}

/// The excitation-only operator of one grid point after
/// [`MamOperator::build_for`] formed the LU of K0,SS (`w.lu`), `kt` and
/// `kpt`: the state map A_z = T_S − C̃ K0,SP T_P into `a` (|S|×r), C̃ s_S into
/// `e` (if not empty; `s` the excitation on all DOFs) and, if `g` is not
/// empty, C̃ = G − Φ_S (Φ_Sᵀ K0,SS Φ_S)⁻¹ Φ_Sᵀ over the G = K0,SS⁻¹ it holds.
/// C̃ v = K0,SS⁻¹ v − Φ_S (Φ_Sᵀ K0,SS Φ_S)⁻¹ Φ_Sᵀ v is applied to the nonzero
/// columns v of K0,SP T_P and to s_S, so that without `g` C̃ is never
/// formed. Err if Φ_Sᵀ K0,SS Φ_S is singular (an exactly zero or non-finite
/// pivot).
#[allow(clippy::too_many_arguments)]
fn excitation_point(
    w: &mut Work,
    g: &mut [f64],
    a: &mut [f64],
    e: &mut [f64],
    s: Option<&[f64]>,
    phi: &[f64],
    modal: &[usize],
    r: usize,
    np: usize,
) -> Result<(), usize> {
    let ns = modal.len();
    let nphi = r - np;
    // Φ_Sᵀ: the modal columns of T on S
    modal_columns_transposed(phi, nphi, &mut w.phit);
    // (K0,SS Φ_S)ᵀ: row c = Σ_l Φ_lc K0[S, s_l]
    w.kphit.fill(0.0);
    for c in 0..nphi {
        let out = &mut w.kphit[c * ns..(c + 1) * ns];
        for (l, &s) in modal.iter().enumerate() {
            let x = w.phit[c * ns + l];
            if x != 0.0 {
                axpy(out, x, &w.kt[s * ns..(s + 1) * ns]);
            }
        }
    }
    for c in 0..nphi {
        for b in 0..nphi {
            w.khat[c * nphi + b] = dot(
                &w.phit[c * ns..(c + 1) * ns],
                &w.kphit[b * ns..(b + 1) * ns],
            );
        }
    }
    w.lu_hat.factor_with(&w.khat, PivotTol::Absolute(0.0))?;
    // C̃ v into w.v (v given in w.v): K0,SS⁻¹ v − Φ_S K̂⁻¹ (Φ_Sᵀ v)
    let compliance_times = |w: &mut Work| {
        for c in 0..nphi {
            w.y[c] = dot(&w.phit[c * ns..(c + 1) * ns], &w.v);
        }
        w.lu_hat.solve(&mut w.y);
        w.lu.solve(&mut w.v);
        for c in 0..nphi {
            axpy(&mut w.v, -w.y[c], &w.phit[c * ns..(c + 1) * ns]);
        }
    };
    // A_z = T_S − C̃ K0,SP T_P over the nonzero columns of K0,SP T_P
    let st = r;
    for i in 0..ns {
        a[i * st..i * st + np].fill(0.0);
        a[i * st + np..i * st + r].copy_from_slice(&phi[i * nphi..(i + 1) * nphi]);
    }
    for j in 0..r {
        let col = &w.kpt[j * ns..(j + 1) * ns];
        if col.iter().any(|&x| x != 0.0) {
            w.v.copy_from_slice(col);
            compliance_times(w);
            for i in 0..ns {
                a[i * st + j] -= w.v[i];
            }
        }
    }
    if let (false, Some(s)) = (e.is_empty(), s) {
        for (v, &l) in w.v.iter_mut().zip(modal) {
            *v = s[l];
        }
        compliance_times(w);
        e.copy_from_slice(&w.v);
    }
    if !g.is_empty() {
        // (Φ_Sᵀ K0,SS Φ_S)⁻¹ Φ_Sᵀ by solving for Φ_Sᵀ, then C̃ = G − Φ_S W
        w.w.copy_from_slice(&w.phit);
        w.lu_hat.solve_many(&mut w.w, ns);
        for i in 0..ns {
            let out = &mut g[i * ns..(i + 1) * ns];
            for c in 0..nphi {
                let x = w.phit[c * ns + i];
                if x != 0.0 {
                    axpy(out, -x, &w.w[c * ns..(c + 1) * ns]);
                }
            }
        }
    }
    Ok(())
}

/// X = A⁻¹ B into `x` (row-major |S|×k) with the factors `lu` of A, B given
/// transposed in `bt` (k×|S|, row c = column c of B; overwritten). Column by
/// column with the unrolled solves of |S| ≤ [`SMALL_MAX`], else in one
/// row-oriented pass over the factors: the same bits ([`Lu::solve_many`]).
fn solve_transposed(lu: &Lu<f64>, bt: &mut [f64], ns: usize, x: &mut [f64]) {
    if ns <= SMALL_MAX {
        for col in bt.chunks_exact_mut(ns) {
            lu.solve(col);
        }
        transpose_into(bt, ns, x);
    } else {
        transpose_into(bt, ns, x);
        lu.solve_many(x, bt.len() / ns);
    }
}

/// `out` = the transpose of the row-major (len/cols)×`cols` `x`.
fn transpose_into(x: &[f64], cols: usize, out: &mut [f64]) {
    let rows = x.len() / cols;
    for (j, row) in x.chunks_exact(cols).enumerate() {
        for (i, &v) in row.iter().enumerate() {
            out[i * rows + j] = v;
        }
    }
}

/// The rows `modal` of the row-major n×n `x`, transposed: `xt[l·|S| + i]` =
/// x[modal[i], l].
fn rows_transposed(x: &[f64], n: usize, modal: &[usize], xt: &mut [f64]) {
    let ns = modal.len();
    for (i, &s) in modal.iter().enumerate() {
        for (l, &v) in x[s * n..(s + 1) * n].iter().enumerate() {
            xt[l * ns + i] = v;
        }
    }
}

/// outᵀ += α (X[S, over] T[over, :])ᵀ: row j of `out` (r×ns) gains
/// α T_lj times row l of `xt` (X on the rows S transposed, n×ns) for l in
/// `over`; the exact zeros of the row-major n×r `t` are skipped.
fn add_times_basis(
    out: &mut [f64],
    xt: &[f64],
    ns: usize,
    t: &[f64],
    r: usize,
    over: &[usize],
    alpha: f64,
) {
    for &l in over {
        let x = &xt[l * ns..(l + 1) * ns];
        for (j, &tv) in t[l * r..(l + 1) * r].iter().enumerate() {
            if tv != 0.0 {
                axpy(&mut out[j * ns..(j + 1) * ns], alpha * tv, x);
            }
        }
    }
}

fn table(data: Vec<f64>, len: usize) -> Table {
    Table {
        slices: data.len() / len.max(1),
        len,
        data,
    }
}
