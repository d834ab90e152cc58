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
//! In the tables: A_z = T_S − C̃ K0,SP T_P, A_ż = A_z̈ = 0, the input map
//! 0, the excitation map C̃ s_S and `compliance` = C̃.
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

use nalgebra::DMatrix;

use super::reduced::ReducedModel;
use super::{AmiTables, Correction};
use crate::ltv::data::{GridPoint, Table};

/// One grid point's operator while it is built: the compliance entries,
/// the state-map entries and the compliance G.
type PointOperator = (Vec<f64>, Vec<f64>, DMatrix<f64>);

/// The MAM operator of one [`ReducedModel`].
#[derive(Clone, Debug, PartialEq)]
pub struct MamOperator {
    /// |S|, r, inputs m.
    pub ns: usize,
    pub r: usize,
    pub m: usize,
    /// G = K0,SS⁻¹ (|S|×|S|); C̃ for [`Correction::Excitation`].
    pub compliance: Table,
    /// [A_z A_ż A_z̈] (|S|×3r).
    pub state_map: Table,
    /// G B_S (|S|×m); 0 for [`Correction::Excitation`].
    pub input: Table,
    /// G s_S (|S|), if the tables have s.
    pub excitation: Option<Table>,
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
    /// grid point.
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
        let nt = d.t.len();
        let basis_const = model.basis.is_constant();
        let nk = if basis_const && d.matrices_constant() {
            1
        } else {
            nt
        };
        // the grid points are independent: on the available cores, the
        // same bit for bit
        let per_point = crate::parallel::map_chunks(
            nk,
            crate::parallel::default_threads(),
            || (),
            |_, k| -> Result<PointOperator, String> {
                let (mut g_all, mut a_all) = (Vec::new(), Vec::new());
                let full = |tb: &Table| DMatrix::from_row_slice(n, n, tb.slice(k));
                let bas = |tb: &Table| DMatrix::from_row_slice(n, r, tb.slice(k));
                let (km, t0) = (full(&d.stiffness), bas(&model.basis));
                let kss = DMatrix::from_fn(ns, ns, |i, j| km[(modal[i], modal[j])]);
                let g = kss.clone().lu().try_inverse().ok_or_else(|| {
                    format!(
                        "AMI mode acceleration: K0 on the modal DOFs is singular at t = {} s",
                        d.t[k]
                    )
                })?;
                let rows = |a: &DMatrix<f64>| DMatrix::from_fn(ns, r, |i, j| a[(modal[i], j)]);
                let mut kp_tp = DMatrix::zeros(ns, r);
                for i in 0..ns {
                    for j in 0..r {
                        kp_tp[(i, j)] = phys
                            .iter()
                            .map(|&p| km[(modal[i], p)] * t0[(p, j)])
                            .sum::<f64>();
                    }
                }
                let (g, a_z, a_zd, a_zdd) = if inputs_corrected {
                    let (mm, cm) = (full(&d.mass), full(&d.damping));
                    let (t1, t2) = (bas(&model.basis_d), bas(&model.basis_dd));
                    let a_z = -(&g * (rows(&(&mm * &t2 + &cm * &t1)) + kp_tp));
                    let a_zd = -(&g * rows(&(2.0 * (&mm * &t1) + &cm * &t0)));
                    let a_zdd = -(&g * rows(&(&mm * &t0)));
                    (g, a_z, a_zd, a_zdd)
                } else {
                    let t_s = rows(&t0);
                    let np = phys.len();
                    let phi = t_s.columns(np, r - np).into_owned();
                    let khat = phi.transpose() * &kss * &phi;
                    let khat_inv = khat.lu().try_inverse().ok_or_else(|| {
                        format!(
                        "AMI excitation correction: the modal stiffness is singular at t = {} s",
                        d.t[k]
                    )
                    })?;
                    let ct = &g - &phi * khat_inv * phi.transpose();
                    let a_z = &t_s - &ct * kp_tp;
                    (ct, a_z, DMatrix::zeros(ns, r), DMatrix::zeros(ns, r))
                };
                for i in 0..ns {
                    for j in 0..ns {
                        g_all.push(g[(i, j)]);
                    }
                    for a in [&a_z, &a_zd, &a_zdd] {
                        for j in 0..r {
                            a_all.push(a[(i, j)]);
                        }
                    }
                }
                Ok((g_all, a_all, g))
            },
            || "an AMI mode-acceleration thread panicked".to_string(),
        )?;
        let (mut g_all, mut a_all) = (Vec::new(), Vec::new());
        let mut g_mats = Vec::with_capacity(nk);
        for (gk, ak, g) in per_point {
            g_all.extend(gk);
            a_all.extend(ak);
            g_mats.push(g);
        }
        let g_at = |k: usize| &g_mats[k.min(nk - 1)];
        let in_slices = if nk == 1 && d.input.is_constant() {
            1
        } else {
            nt
        };
        let mut gb = Vec::new();
        for k in 0..in_slices {
            let p = if inputs_corrected {
                let b = d.input.slice(k);
                let bs = DMatrix::from_fn(ns, m_in, |i, j| b[modal[i] * m_in + j]);
                g_at(k) * bs
            } else {
                DMatrix::zeros(ns, m_in)
            };
            for i in 0..ns {
                for j in 0..m_in {
                    gb.push(p[(i, j)]);
                }
            }
        }
        let excitation = d.excitation.as_ref().map(|s| {
            let slices = if nk == 1 && s.is_constant() { 1 } else { nt };
            let mut v = Vec::new();
            for k in 0..slices {
                let sk = s.slice(k);
                let ss = DMatrix::from_fn(ns, 1, |i, _| sk[modal[i]]);
                v.extend((g_at(k) * ss).iter().copied());
            }
            table(v, ns)
        });
        Ok(MamOperator {
            ns,
            r,
            m: m_in,
            compliance: table(g_all, ns * ns),
            state_map: table(a_all, ns * 3 * r),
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
            if let Some(l) = load {
                for (j, &s) in modal.iter().enumerate() {
                    v += self.compliance.value(at, i * ns + j) * l[s];
                }
            }
            let row = i * 3 * r;
            for j in 0..r {
                v += self.state_map.value(at, row + j) * z[j]
                    + self.state_map.value(at, row + r + j) * zd[j]
                    + self.state_map.value(at, row + 2 * r + j) * zdd[j];
            }
            out[i] = v;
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
