//! The modal LTV: the basis T(t) and the reduced matrices on the grid, and
//! [`SecondOrderSystem`] views of the reduced and of the full model.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::cell::RefCell;

use nalgebra::DMatrix;

use super::modal::ModalTrack;
use super::AmiTables;
use crate::integrator::SecondOrderSystem;
use crate::ltv::data::{GridPoint, Table};

/// The modal LTV of one choice of (modes, frozen) on the grid of the data.
///
/// Reduced coordinates z = (δq_P in `phys` order, η_0 … η_{n−1}), r = |P| + n
/// of them; δq = T z with T[P_i, i] = 1 and T[S_a, |P|+j] = φ_j[a].
/// Tables (each constant — one slice — when everything it depends on is):
/// T, Ṫ, T̈ (n×r), M̂, Ĉ, K̂ (r×r), B̂ = TᵀB (r×m), ŝ = Tᵀs (r), ω² of the
/// kept modes (n). Between grid points every table is interpolated linearly
/// in t (as the full LTV tables are), so the reduced matrices at t are the
/// interpolated grid projections, not the projections of the interpolated
/// matrices (the difference is O(Δt²), like the finite-difference Φ̇, Φ̈).
#[derive(Clone, Debug, PartialEq)]
pub struct ReducedModel {
    /// Full DOFs n, reduced DOFs r, kept modes.
    pub n: usize,
    pub r: usize,
    pub modes: usize,
    /// The physical DOFs P and the modal DOFs S.
    pub phys: Vec<usize>,
    pub modal: Vec<usize>,
    pub frozen: bool,
    pub basis: Table,
    pub basis_d: Table,
    pub basis_dd: Table,
    pub mass: Table,
    pub damping: Table,
    pub stiffness: Table,
    pub input: Table,
    pub excitation: Option<Table>,
    pub omega2: Table,
}

impl ReducedModel {
    /// Build the modal LTV of `tables` with the first `modes` tracked modes
    /// of `track` (the lowest at t0), adaptive (`frozen = false`: T(t_k) from
    /// the track, Ṫ, T̈ from its grid derivatives) or frozen (T(t0), Ṫ = T̈ =
    /// 0). Errors: `modes` not in 1..=|S|, or a track of other DOFs.
    pub fn build(
        tables: &AmiTables,
        track: &ModalTrack,
        modes: usize,
        frozen: bool,
    ) -> Result<ReducedModel, String> {
        let d = &*tables.data;
        let n = d.n;
        let ns = tables.modal.len();
        if track.modal != tables.modal {
            return Err("AMI: the modal track belongs to another modal index set".into());
        }
        if modes == 0 || modes > ns {
            return Err(format!(
                "AMI: modes = {modes} must be between 1 and the number of modal DOFs {ns}"
            ));
        }
        let phys = tables.physical();
        let np = phys.len();
        let r = np + modes;
        let nt = d.t.len();
        let basis_slices = if frozen { 1 } else { track.t.len() };
        let basis_of = |k: usize, which: usize| -> DMatrix<f64> {
            let mut b = DMatrix::zeros(n, r);
            if which == 0 {
                for (i, &p) in phys.iter().enumerate() {
                    b[(p, i)] = 1.0;
                }
            }
            if which > 0 && frozen {
                return b;
            }
            let src = match which {
                0 => track.phi_at(k),
                1 => track.phid_at(k),
                _ => track.phidd_at(k),
            };
            for (a, &s) in tables.modal.iter().enumerate() {
                for j in 0..modes {
                    b[(s, np + j)] = src[a * ns + j];
                }
            }
            b
        };
        let mat_slices = if basis_slices == 1 && d.matrices_constant() {
            1
        } else {
            nt
        };
        let mut basis = Vec::new();
        let mut basis_d = Vec::new();
        let mut basis_dd = Vec::new();
        for k in 0..basis_slices {
            push_row_major(&mut basis, &basis_of(k, 0));
            push_row_major(&mut basis_d, &basis_of(k, 1));
            push_row_major(&mut basis_dd, &basis_of(k, 2));
        }
        let tab = |data: Vec<f64>, len: usize| Table {
            slices: data.len() / len.max(1),
            len,
            data,
        };
        let basis = tab(basis, n * r);
        let basis_d = tab(basis_d, n * r);
        let basis_dd = tab(basis_dd, n * r);
        let mat = |tbl: &Table, k: usize| DMatrix::from_row_slice(n, n, tbl.slice(k));
        let bas = |tbl: &Table, k: usize| DMatrix::from_row_slice(n, r, tbl.slice(k));
        // the grid points are independent: on the available cores, the
        // same bit for bit
        let per_point = crate::parallel::map_chunks(
            mat_slices,
            crate::parallel::default_threads(),
            || (),
            |_, k| {
                let (m0, c0, k0) = (mat(&d.mass, k), mat(&d.damping, k), mat(&d.stiffness, k));
                let (t0, t1, t2) = (bas(&basis, k), bas(&basis_d, k), bas(&basis_dd, k));
                // Tᵀ M0, Tᵀ C0 formed once (the products associate as
                // (Tᵀ X) T_i, the same operations as written out per term)
                let tt = t0.transpose();
                let (ttm, ttc) = (&tt * &m0, &tt * &c0);
                let (mut mk, mut ck, mut kk) = (Vec::new(), Vec::new(), Vec::new());
                push_row_major(&mut mk, &(&ttm * &t0));
                push_row_major(&mut ck, &(&ttc * &t0 + 2.0 * (&ttm * &t1)));
                push_row_major(&mut kk, &(&tt * &k0 * &t0 + &ttc * &t1 + &ttm * &t2));
                Ok((mk, ck, kk))
            },
            || "an AMI reduced-model thread panicked".to_string(),
        )?;
        let (mut mh, mut ch, mut kh) = (Vec::new(), Vec::new(), Vec::new());
        for (mk, ck, kk) in per_point {
            mh.extend(mk);
            ch.extend(ck);
            kh.extend(kk);
        }
        let m_in = d.m;
        let in_slices = if basis_slices == 1 && d.input.is_constant() {
            1
        } else {
            nt
        };
        let mut bh = Vec::new();
        for k in 0..in_slices {
            let b = DMatrix::from_row_slice(n, m_in, d.input.slice(k));
            push_row_major(&mut bh, &(bas(&basis, k).transpose() * b));
        }
        let excitation = d.excitation.as_ref().map(|s| {
            let slices = if basis_slices == 1 && s.is_constant() {
                1
            } else {
                nt
            };
            let mut v = Vec::new();
            for k in 0..slices {
                let sk = DMatrix::from_row_slice(n, 1, s.slice(k));
                push_row_major(&mut v, &(bas(&basis, k).transpose() * sk));
            }
            tab(v, r)
        });
        let om_slices = if frozen { 1 } else { track.t.len() };
        let mut om = Vec::new();
        for k in 0..om_slices {
            om.extend_from_slice(&track.omega2_at(k)[..modes]);
        }
        Ok(ReducedModel {
            n,
            r,
            modes,
            phys,
            modal: tables.modal.clone(),
            frozen,
            basis,
            basis_d,
            basis_dd,
            mass: tab(mh, r * r),
            damping: tab(ch, r * r),
            stiffness: tab(kh, r * r),
            input: tab(bh, r * m_in),
            excitation,
            omega2: tab(om, modes),
        })
    }

    /// True if M̂, Ĉ, K̂ do not depend on t.
    pub fn time_invariant(&self) -> bool {
        self.mass.is_constant() && self.damping.is_constant() && self.stiffness.is_constant()
    }

    /// Write T(t), Ṫ(t), T̈(t) (n×r, interpolated at `at`) into the slices.
    pub fn basis_into(&self, at: GridPoint, t: &mut [f64], td: &mut [f64], tdd: &mut [f64]) {
        self.basis.interpolate_into(at, t);
        self.basis_d.interpolate_into(at, td);
        self.basis_dd.interpolate_into(at, tdd);
    }
}

fn push_row_major(out: &mut Vec<f64>, a: &DMatrix<f64>) {
    for i in 0..a.nrows() {
        for j in 0..a.ncols() {
            out.push(a[(i, j)]);
        }
    }
}

/// The modal LTV with a held input u, as a [`SecondOrderSystem`]:
/// M̂ z̈ + Ĉ ż + K̂ z = B̂ u + ŝ + T(t)ᵀ load(t). `buf` (length n) is the
/// workspace for the load callback.
pub struct ReducedSystem<'a> {
    pub tables: &'a AmiTables,
    pub model: &'a ReducedModel,
    pub u: &'a [f64],
    pub buf: &'a RefCell<Vec<f64>>,
}

impl SecondOrderSystem for ReducedSystem<'_> {
    fn dofs(&self) -> usize {
        self.model.r
    }

    fn matrices(&self, t: f64, m: &mut [f64], c: &mut [f64], k: &mut [f64]) {
        let at = self.tables.data.locate(t);
        self.model.mass.interpolate_into(at, m);
        self.model.damping.interpolate_into(at, c);
        self.model.stiffness.interpolate_into(at, k);
    }

    fn force(&self, t: f64, f: &mut [f64]) {
        let md = self.model;
        let at = self.tables.data.locate(t);
        let (r, nu) = (md.r, self.u.len());
        match &md.excitation {
            Some(s) => s.interpolate_into(at, &mut f[..r]),
            None => f.fill(0.0),
        }
        // held inputs are mostly zero (σ_in): skip them (0·b adds nothing);
        // every f_i sums its terms in the order of j
        let tab = &md.input;
        let lower = tab.slice(at.i);
        let upper = (tab.slices > 1 && at.w != 0.0).then(|| tab.slice(at.i + 1));
        for (j, &uj) in self.u.iter().enumerate() {
            if uj == 0.0 {
                continue;
            }
            // column j of B̂ interpolated as `Table::value` does
            let rows = f.iter_mut().zip(lower[j..].iter().step_by(nu.max(1)));
            match upper {
                None => rows.for_each(|(fi, &a)| *fi += a * uj),
                Some(upper) => {
                    for ((fi, &a), &b) in rows.zip(upper[j..].iter().step_by(nu.max(1))) {
                        *fi += (a + at.w * (b - a)) * uj;
                    }
                }
            }
        }
        if let Some(load) = &self.tables.load {
            let mut buf = self.buf.borrow_mut();
            load(t, &mut buf);
            for (a, &ra) in buf.iter().enumerate() {
                if ra != 0.0 {
                    for i in 0..r {
                        f[i] += md.basis.value(at, a * r + i) * ra;
                    }
                }
            }
        }
    }

    fn time_invariant(&self) -> bool {
        self.model.time_invariant()
    }
}

/// The full LTV of the tables with a held input u, as a
/// [`SecondOrderSystem`] (the reference the reduction is compared with):
/// M0 δq̈ + C0 δq̇ + K0 δq = B u + s + load(t), tables interpolated linearly.
pub struct FullLtv<'a> {
    pub tables: &'a AmiTables,
    pub u: &'a [f64],
}

impl SecondOrderSystem for FullLtv<'_> {
    fn dofs(&self) -> usize {
        self.tables.data.n
    }

    fn matrices(&self, t: f64, m: &mut [f64], c: &mut [f64], k: &mut [f64]) {
        let d = &*self.tables.data;
        let at = d.locate(t);
        d.mass.interpolate_into(at, m);
        d.damping.interpolate_into(at, c);
        d.stiffness.interpolate_into(at, k);
    }

    fn force(&self, t: f64, f: &mut [f64]) {
        self.tables.load_into(t, self.u, f);
    }

    fn time_invariant(&self) -> bool {
        self.tables.data.matrices_constant()
    }
}
