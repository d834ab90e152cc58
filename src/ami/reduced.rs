//! The modal LTV: the basis T(t) and the reduced matrices on the grid, and
//! [`SecondOrderSystem`] views of the reduced and of the full model.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use std::cell::RefCell;

use super::modal::ModalTrack;
use super::{AmiTables, Matrix};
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
    /// the track, Ṫ, T̈ from its grid derivatives, formed for those columns
    /// if it holds none: [`ModalTrack::leading`]) or frozen (T(t0), Ṫ = T̈ =
    /// 0). Errors: `modes` not in 1..=`track.width` (|S| for a modal
    /// analysis, the basis of an augmented track), or a track of other DOFs.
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
        if modes == 0 || modes > track.width {
            return Err(format!(
                "AMI: modes = {modes} must be between 1 and the number of modal DOFs {ns} (the track's {} columns)",
                track.width
            ));
        }
        // a modal analysis holds no Φ̇, Φ̈: those of the columns used
        let leading;
        let track = if track.has_derivatives() || frozen {
            track
        } else {
            leading = track.leading(modes)?;
            &leading
        };
        let phys = tables.physical();
        let np = phys.len();
        let modal = &tables.modal;
        let r = np + modes;
        let nt = d.t.len();
        let basis_slices = if frozen { 1 } else { track.t.len() };
        // T (which = 0: unit columns on P, Φ on S), Ṫ, T̈ (Φ̇, Φ̈ on S only;
        // zero when frozen), n×r row-major per slice
        let basis_of = |which: usize| -> Vec<f64> {
            let mut b = vec![0.0; basis_slices * n * r];
            for k in 0..basis_slices {
                let bk = &mut b[k * n * r..(k + 1) * n * r];
                if which == 0 {
                    for (i, &p) in phys.iter().enumerate() {
                        bk[p * r + i] = 1.0;
                    }
                } else if frozen {
                    continue;
                }
                let src = match which {
                    0 => track.phi_at(k),
                    1 => track.phid_at(k),
                    _ => track.phidd_at(k),
                };
                let w = track.width;
                for (a, &s) in modal.iter().enumerate() {
                    bk[s * r + np..s * r + r].copy_from_slice(&src[a * w..a * w + modes]);
                }
            }
            b
        };
        let mat_slices = if basis_slices == 1 && tables.matrices_constant() {
            1
        } else {
            nt
        };
        let tab = |data: Vec<f64>, len: usize| Table {
            slices: data.len() / len.max(1),
            len,
            data,
        };
        let basis = tab(basis_of(0), n * r);
        let basis_d = tab(basis_of(1), n * r);
        let basis_dd = tab(basis_of(2), n * r);
        let shape = Structure {
            n,
            r,
            phys: &phys,
            modal,
        };
        // the grid points are independent: on the available cores, the
        // same bit for bit. Per point Z = Tᵀ X for X = M0, C0, K0 (r×n),
        // then M̂ = Z_M T, Ĉ = Z_C T + 2 Z_M Ṫ, K̂ = Z_K T + Z_C Ṫ + Z_M T̈
        // (the workspace: the three Z, their modal columns, Φᵀ, Φ̇ᵀ, Φ̈ᵀ and
        // the n×n matrix where it is formed)
        let (mut mh, mut ch, mut kh) = (
            vec![0.0; mat_slices * r * r],
            vec![0.0; mat_slices * r * r],
            vec![0.0; mat_slices * r * r],
        );
        crate::parallel::fill_chunks(
            mat_slices,
            crate::parallel::default_threads(),
            [&mut mh, &mut ch, &mut kh],
            [r * r; 3],
            || Workspace::new(n, r, ns, modes),
            |w, k, out| {
                let t = [basis.slice(k), basis_d.slice(k), basis_dd.slice(k)];
                let used = if frozen { 1 } else { 3 };
                for (v, tv) in t.iter().enumerate().take(used) {
                    shape.modal_columns_transposed(tv, &mut w.phit[v]);
                }
                let matrices = [Matrix::Mass, Matrix::Damping, Matrix::Stiffness];
                for (x, which) in matrices.into_iter().enumerate() {
                    let xk = tables.matrix_at(which, k, &mut w.full);
                    shape.transpose_times(t[0], xk, n, &mut w.z[x]);
                    shape.modal_columns(&w.z[x], n, &mut w.zs[x]);
                }
                // (which Z, which basis: 0 T, 1 Ṫ, 2 T̈, factor) per matrix
                let terms: [&[(usize, usize, f64)]; 3] = [
                    &[(0, 0, 1.0)],
                    &[(1, 0, 1.0), (0, 1, 2.0)],
                    &[(2, 0, 1.0), (1, 1, 1.0), (0, 2, 1.0)],
                ];
                for (o, list) in out.into_iter().zip(terms) {
                    for &(x, v, f) in list.iter().filter(|e| e.1 < used) {
                        shape.times_basis(&w.z[x], &w.zs[x], &w.phit[v], v == 0, f, o);
                    }
                }
                Ok(())
            },
            || "an AMI reduced-model thread panicked".to_string(),
        )?;
        let m_in = d.m;
        let in_slices = if basis_slices == 1 && d.input.is_constant() {
            1
        } else {
            nt
        };
        let mut bh = vec![0.0; in_slices * r * m_in];
        for (k, o) in bh.chunks_exact_mut(r * m_in.max(1)).enumerate() {
            shape.transpose_times_sparse(basis.slice(k), d.input.slice(k), m_in, o);
        }
        let excitation = d.excitation.as_ref().map(|s| {
            let slices = if basis_slices == 1 && s.is_constant() {
                1
            } else {
                nt
            };
            let mut v = vec![0.0; slices * r];
            for (k, o) in v.chunks_exact_mut(r).enumerate() {
                shape.transpose_times_sparse(basis.slice(k), s.slice(k), 1, o);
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

/// The shape of a basis T = [unit columns on P | Φ on S] (n×r, row-major;
/// columns 0..|P| are the physical DOFs in `phys` order, the rest modal):
/// products with it that touch only its possibly nonzero entries.
struct Structure<'a> {
    n: usize,
    r: usize,
    phys: &'a [usize],
    modal: &'a [usize],
}

impl Structure<'_> {
    /// Φᵀ (modes × |S|, row-major) of the modal columns of B.
    fn modal_columns_transposed(&self, b: &[f64], phit: &mut [f64]) {
        modal_columns_transposed(b, self.r, self.phys.len(), self.modal, phit);
    }

    /// The columns on S of Z (r×cols) into zs (r×|S|).
    fn modal_columns(&self, z: &[f64], cols: usize, zs: &mut [f64]) {
        let ns = self.modal.len();
        for (zr, o) in z.chunks_exact(cols).zip(zs.chunks_exact_mut(ns)) {
            for (oa, &s) in o.iter_mut().zip(self.modal) {
                *oa = zr[s];
            }
        }
    }

    /// out += f · Z B (r×r) for the basis B given by its modal columns
    /// transposed (`phit`, modes × |S|) and, if `unit`, its unit columns on
    /// P; `zs` the columns on S of Z (r×|S|).
    fn times_basis(
        &self,
        z: &[f64],
        zs: &[f64],
        phit: &[f64],
        unit: bool,
        f: f64,
        out: &mut [f64],
    ) {
        let (n, r, np, ns) = (self.n, self.r, self.phys.len(), self.modal.len());
        for i in 0..r {
            let row = &mut out[i * r..(i + 1) * r];
            if unit {
                for (o, &p) in row.iter_mut().zip(self.phys) {
                    *o += f * z[i * n + p];
                }
            }
            let zi = &zs[i * ns..(i + 1) * ns];
            for (o, ph) in row[np..].iter_mut().zip(phit.chunks_exact(ns)) {
                *o += f * dot(zi, ph);
            }
        }
    }

    /// out = Bᵀ Y (r×cols) for B of this shape with its unit columns (T)
    /// and Y n×cols, row-major.
    fn transpose_times(&self, b: &[f64], y: &[f64], cols: usize, out: &mut [f64]) {
        let (r, np) = (self.r, self.phys.len());
        out.fill(0.0);
        for (i, &p) in self.phys.iter().enumerate() {
            out[i * cols..(i + 1) * cols].copy_from_slice(&y[p * cols..(p + 1) * cols]);
        }
        for &s in self.modal {
            let ys = &y[s * cols..(s + 1) * cols];
            for (j, &c) in b[s * r + np..(s + 1) * r].iter().enumerate() {
                if c != 0.0 {
                    let row = &mut out[(np + j) * cols..(np + j + 1) * cols];
                    for (o, &v) in row.iter_mut().zip(ys) {
                        *o += c * v;
                    }
                }
            }
        }
    }

    /// [`Structure::transpose_times`] for a sparse Y (B: unit entries): the
    /// same sums (over the modal DOFs in ascending order), visiting only
    /// the nonzero entries of Y.
    fn transpose_times_sparse(&self, b: &[f64], y: &[f64], cols: usize, out: &mut [f64]) {
        let (r, np) = (self.r, self.phys.len());
        out.fill(0.0);
        for (i, &p) in self.phys.iter().enumerate() {
            out[i * cols..(i + 1) * cols].copy_from_slice(&y[p * cols..(p + 1) * cols]);
        }
        for &s in self.modal {
            let bs = &b[s * r + np..(s + 1) * r];
            for (c, &v) in y[s * cols..(s + 1) * cols].iter().enumerate() {
                if v != 0.0 {
                    for (j, &bj) in bs.iter().enumerate() {
                        out[(np + j) * cols + c] += bj * v;
                    }
                }
            }
        }
    }
}

/// Σ a_i b_i in four interleaved partial sums (equal lengths).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Φ_Sᵀ ((r − np) × |S|, row-major) of a basis B = [unit columns on the np
/// physical DOFs | Φ] (n×r, row-major): the rows `modal` of its modal
/// columns, transposed.
pub(super) fn modal_columns_transposed(
    b: &[f64],
    r: usize,
    np: usize,
    modal: &[usize],
    phit: &mut [f64],
) {
    let ns = modal.len();
    for (a, &s) in modal.iter().enumerate() {
        for (j, &v) in b[s * r + np..(s + 1) * r].iter().enumerate() {
            phit[j * ns + a] = v;
        }
    }
}

/// The per-point workspace of [`ReducedModel::build`].
struct Workspace {
    /// Tᵀ M0, Tᵀ C0, Tᵀ K0 (r×n).
    z: [Vec<f64>; 3],
    /// Their columns on S (r×|S|).
    zs: [Vec<f64>; 3],
    /// Φᵀ, Φ̇ᵀ, Φ̈ᵀ of the kept modes (modes × |S|).
    phit: [Vec<f64>; 3],
    /// C0 or K0 of the grid point where it is formed
    /// ([`AmiTables::matrix_at`], n×n).
    full: Vec<f64>,
}

impl Workspace {
    fn new(n: usize, r: usize, ns: usize, modes: usize) -> Self {
        Workspace {
            z: std::array::from_fn(|_| vec![0.0; r * n]),
            zs: std::array::from_fn(|_| vec![0.0; r * ns]),
            phit: std::array::from_fn(|_| vec![0.0; modes * ns]),
            full: vec![0.0; n * n],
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
        let tb = self.tables;
        let at = tb.data.locate(t);
        // C with k as the workspace, then K with m, then M (none)
        tb.interpolate_into(Matrix::Damping, at, c, k);
        tb.interpolate_into(Matrix::Stiffness, at, k, m);
        tb.mass_interpolated(at, m);
    }

    fn force(&self, t: f64, f: &mut [f64]) {
        self.tables.load_into(t, self.u, f);
    }

    fn time_invariant(&self) -> bool {
        self.tables.matrices_constant()
    }
}
