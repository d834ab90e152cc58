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
/// the basis on S, Φ, Φ̇, Φ̈ (|S|×modes: T = [unit columns on P | Φ on S],
/// Ṫ = [0 | Φ̇], T̈ = [0 | Φ̈]; dense n×r slices by
/// [`ReducedModel::basis_slice_into`] and [`ReducedModel::basis_into`]),
/// M̂, Ĉ, K̂ (r×r), B̂ = TᵀB (r×m; not stored when B is constant with unit
/// columns: then column j of B̂ is row `input_dofs[j]` of T), ŝ = Tᵀs (r),
/// ω² of the kept modes (n). Between grid points every table is
/// interpolated linearly in t (as the full LTV tables are), so the reduced
/// matrices at t are the interpolated grid projections, not the
/// projections of the interpolated matrices (the difference is O(Δt²),
/// like the finite-difference Φ̇, Φ̈).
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
    /// Φ, Φ̇, Φ̈ on S (|S|×modes per slice, row a = DOF `modal[a]`; Φ̇ = Φ̈
    /// = 0, one slice, when frozen).
    pub phi: Table,
    pub phi_d: Table,
    pub phi_dd: Table,
    pub mass: Table,
    pub damping: Table,
    pub stiffness: Table,
    /// B̂ = TᵀB (r×m), or None when B is constant with unit columns (B e_j
    /// = e_{input_dofs[j]}: B̂ e_j is that row of T).
    pub input: Option<Table>,
    pub input_dofs: Vec<usize>,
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
        check_track(tables, track, modes)?;
        if frozen {
            return Self::on_basis(tables, track, frozen_basis(track, modes), modes, true);
        }
        // the leading columns with their Φ̇, Φ̈ (formed for them when the
        // track is a modal analysis, which holds none)
        let mut narrow = track.leading(modes)?;
        let basis = basis_moved(&mut narrow);
        Self::on_basis(tables, &narrow, basis, modes, false)
    }

    /// [`ReducedModel::build`] taking the track: its Φ, Φ̇, Φ̈ become the
    /// model's basis tables without a copy when it holds exactly the
    /// `modes` columns with their derivatives (an augmented track), or are
    /// the [`ModalTrack::leading`] columns of an analysis; the same model
    /// as `build`.
    pub fn build_owned(
        tables: &AmiTables,
        mut track: ModalTrack,
        modes: usize,
        frozen: bool,
    ) -> Result<ReducedModel, String> {
        if frozen {
            return Self::build(tables, &track, modes, true);
        }
        check_track(tables, &track, modes)?;
        if track.width != modes || !track.has_derivatives() {
            track = track.leading(modes)?;
        }
        let basis = basis_moved(&mut track);
        Self::on_basis(tables, &track, basis, modes, false)
    }

    /// The model on the basis tables [Φ, Φ̇, Φ̈] of `track`'s first `modes`
    /// columns (ω² from `track`).
    fn on_basis(
        tables: &AmiTables,
        track: &ModalTrack,
        basis: [Table; 3],
        modes: usize,
        frozen: bool,
    ) -> Result<ReducedModel, String> {
        let d = &*tables.data;
        let n = d.n;
        let ns = tables.modal.len();
        let phys = tables.physical();
        let np = phys.len();
        let modal = &tables.modal;
        let r = np + modes;
        let nt = d.t.len();
        let [phi, phi_d, phi_dd] = basis;
        let basis_slices = phi.slices;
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
                let t = [phi.slice(k), phi_d.slice(k), phi_dd.slice(k)];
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
        let input_dofs = unit_columns(&d.input, n, m_in).unwrap_or_default();
        let input = (input_dofs.len() != m_in || m_in == 0).then(|| {
            let in_slices = if basis_slices == 1 && d.input.is_constant() {
                1
            } else {
                nt
            };
            let mut bh = vec![0.0; in_slices * r * m_in];
            for (k, o) in bh.chunks_exact_mut(r * m_in.max(1)).enumerate() {
                shape.transpose_times_sparse(phi.slice(k), d.input.slice(k), m_in, o);
            }
            tab(bh, r * m_in)
        });
        let input_dofs = if input.is_some() {
            Vec::new()
        } else {
            input_dofs
        };
        let excitation = d.excitation.as_ref().map(|s| {
            let slices = if basis_slices == 1 && s.is_constant() {
                1
            } else {
                nt
            };
            let mut v = vec![0.0; slices * r];
            for (k, o) in v.chunks_exact_mut(r).enumerate() {
                shape.transpose_times_sparse(phi.slice(k), s.slice(k), 1, o);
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
            phi,
            phi_d,
            phi_dd,
            mass: tab(mh, r * r),
            damping: tab(ch, r * r),
            stiffness: tab(kh, r * r),
            input,
            input_dofs,
            excitation,
            omega2: tab(om, modes),
        })
    }

    /// True if M̂, Ĉ, K̂ do not depend on t.
    pub fn time_invariant(&self) -> bool {
        self.mass.is_constant() && self.damping.is_constant() && self.stiffness.is_constant()
    }

    /// Write T(t), Ṫ(t), T̈(t) (n×r, interpolated at `at`) into the slices:
    /// Φ, Φ̇, Φ̈ interpolated entry by entry as [`Table::interpolate_into`]
    /// does, the unit and zero entries set (the values interpolating them
    /// gives: the same bits as interpolating dense tables).
    pub fn basis_into(&self, at: GridPoint, t: &mut [f64], td: &mut [f64], tdd: &mut [f64]) {
        for (which, out) in [t, td, tdd].into_iter().enumerate() {
            self.basis_part_into(which, at, out);
        }
    }

    /// Grid slice k (clamped) of T (`which` = 0), Ṫ (1) or T̈ (2), n×r, into
    /// `out`.
    pub fn basis_slice_into(&self, which: usize, k: usize, out: &mut [f64]) {
        self.basis_part_into(which, GridPoint { i: k, w: 0.0 }, out);
    }

    /// T (`which` = 0), Ṫ (1) or T̈ (2) at `at` (n×r) into `out`: zeros,
    /// the unit entries of T, and Φ, Φ̇ or Φ̈ by [`Table::value`] (the grid
    /// slice itself where w = 0).
    fn basis_part_into(&self, which: usize, at: GridPoint, out: &mut [f64]) {
        let tab = [&self.phi, &self.phi_d, &self.phi_dd][which];
        out.fill(0.0);
        if which == 0 {
            for (i, &p) in self.phys.iter().enumerate() {
                out[p * self.r + i] = 1.0;
            }
        }
        let (m, np) = (self.modes, self.phys.len());
        for (a, &s) in self.modal.iter().enumerate() {
            let o = &mut out[s * self.r + np..(s + 1) * self.r];
            for (c, oc) in o.iter_mut().enumerate() {
                *oc = tab.value(at, a * m + c);
            }
        }
    }

    /// T's entry (DOF `a`, column `i`) interpolated at `at`.
    pub fn basis_value(&self, at: GridPoint, a: usize, i: usize) -> f64 {
        let np = self.phys.len();
        match (i < np, self.modal.binary_search(&a)) {
            (true, _) => f64::from(u8::from(self.phys[i] == a)),
            (false, Ok(s)) => self.phi.value(at, s * self.modes + i - np),
            (false, Err(_)) => 0.0,
        }
    }
}

/// Error unless `track` is of the modal set of `tables` and has at least
/// `modes` ≥ 1 columns.
fn check_track(tables: &AmiTables, track: &ModalTrack, modes: usize) -> Result<(), String> {
    if track.modal != tables.modal {
        return Err("AMI: the modal track belongs to another modal index set".into());
    }
    if modes == 0 || modes > track.width {
        return Err(format!(
            "AMI: modes = {modes} must be between 1 and the number of modal DOFs {} (the track's {} columns)",
            tables.modal.len(),
            track.width
        ));
    }
    Ok(())
}

/// The frozen basis [Φ(t0), 0, 0] of the first `modes` columns of `track`
/// (|S|×modes, one slice each).
fn frozen_basis(track: &ModalTrack, modes: usize) -> [Table; 3] {
    let len = track.size() * modes;
    let mut phi = Vec::with_capacity(len);
    for row in track.phi_at(0).chunks_exact(track.width) {
        phi.extend_from_slice(&row[..modes]);
    }
    let table = |data: Vec<f64>| Table {
        slices: 1,
        len,
        data,
    };
    [table(phi), table(vec![0.0; len]), table(vec![0.0; len])]
}

/// [Φ, Φ̇, Φ̈] taken out of a track that holds exactly its basis columns
/// with their derivatives (no copy; the track keeps t, ω² and its events).
fn basis_moved(track: &mut ModalTrack) -> [Table; 3] {
    let (slices, len) = (track.t.len(), track.size() * track.width);
    let take = |v: &mut Vec<f64>| Table {
        slices,
        len,
        data: std::mem::take(v),
    };
    [
        take(&mut track.phi),
        take(&mut track.phid),
        take(&mut track.phidd),
    ]
}

/// The DOF of every column of a constant n×m `b` whose columns are unit
/// vectors (one entry 1, the others 0), or None.
fn unit_columns(b: &Table, n: usize, m: usize) -> Option<Vec<usize>> {
    if !b.is_constant() {
        return None;
    }
    let b = b.slice(0);
    (0..m)
        .map(|j| {
            let mut dof = None;
            for a in 0..n {
                match b[a * m + j] {
                    0.0 => {}
                    1.0 if dof.is_none() => dof = Some(a),
                    _ => return None,
                }
            }
            dof
        })
        .collect()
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
    /// Φᵀ (modes × |S|, row-major) of Φ (|S|×modes).
    fn modal_columns_transposed(&self, phi: &[f64], phit: &mut [f64]) {
        modal_columns_transposed(phi, self.r - self.phys.len(), phit);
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
            // two columns at a time (one pass over z_i; each dot as `dot`)
            let mut pairs = row[np..].chunks_exact_mut(2).zip(phit.chunks_exact(2 * ns));
            for (o, ph) in &mut pairs {
                let (d0, d1) = dot2(zi, &ph[..ns], &ph[ns..]);
                o[0] += f * d0;
                o[1] += f * d1;
            }
            let done = 2 * ((r - np) / 2);
            for (o, ph) in row[np + done..]
                .iter_mut()
                .zip(phit[done * ns..].chunks_exact(ns))
            {
                *o += f * dot(zi, ph);
            }
        }
    }

    /// out = Bᵀ Y (r×cols) for B = [unit columns on P | Φ on S] of this
    /// shape (Φ given, |S|×modes) and Y n×cols, row-major.
    fn transpose_times(&self, phi: &[f64], y: &[f64], cols: usize, out: &mut [f64]) {
        let (r, np) = (self.r, self.phys.len());
        let m = r - np;
        out.fill(0.0);
        for (i, &p) in self.phys.iter().enumerate() {
            out[i * cols..(i + 1) * cols].copy_from_slice(&y[p * cols..(p + 1) * cols]);
        }
        // two output rows at a time (one pass over each row of Y); every
        // entry sums over S in ascending order (an exact zero of B adds ±0
        // to a sum that starts at +0 and is never −0: the same bits as
        // skipping it)
        let nphi = r - np;
        let (_, modal_rows) = out.split_at_mut(np * cols);
        let mut blocks = modal_rows.chunks_exact_mut(2 * cols);
        let mut j = 0;
        for block in &mut blocks {
            let (o0, o1) = block.split_at_mut(cols);
            for (a, &s) in self.modal.iter().enumerate() {
                let ys = &y[s * cols..(s + 1) * cols];
                let (c0, c1) = (phi[a * m + j], phi[a * m + j + 1]);
                for ((a, e), &v) in o0.iter_mut().zip(o1.iter_mut()).zip(ys) {
                    *a += c0 * v;
                    *e += c1 * v;
                }
            }
            j += 2;
        }
        if j < nphi {
            let o0 = blocks.into_remainder();
            for (a, &s) in self.modal.iter().enumerate() {
                let ys = &y[s * cols..(s + 1) * cols];
                let c0 = phi[a * m + j];
                for (a, &v) in o0.iter_mut().zip(ys) {
                    *a += c0 * v;
                }
            }
        }
    }

    /// [`Structure::transpose_times`] for a sparse Y (B: unit entries): the
    /// same sums (over the modal DOFs in ascending order), visiting only
    /// the nonzero entries of Y.
    fn transpose_times_sparse(&self, phi: &[f64], y: &[f64], cols: usize, out: &mut [f64]) {
        let (r, np) = (self.r, self.phys.len());
        let m = r - np;
        out.fill(0.0);
        for (i, &p) in self.phys.iter().enumerate() {
            out[i * cols..(i + 1) * cols].copy_from_slice(&y[p * cols..(p + 1) * cols]);
        }
        for (a, &s) in self.modal.iter().enumerate() {
            let bs = &phi[a * m..(a + 1) * m];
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

/// Σ a_i b_i of the last (fewer than four) entries, in order.
fn tail(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// ([`dot`](a, b), [`dot`](a, c)) in one pass over a: the same bits.
fn dot2(a: &[f64], b: &[f64], c: &[f64]) -> (f64, f64) {
    let (mut p, mut q) = ([0.0; 4], [0.0; 4]);
    let (ca, cb, cc) = (a.chunks_exact(4), b.chunks_exact(4), c.chunks_exact(4));
    let tail_b = tail(ca.remainder(), cb.remainder());
    let tail_c = tail(ca.remainder(), cc.remainder());
    for ((x, y), z) in ca.zip(cb).zip(cc) {
        for l in 0..4 {
            p[l] += x[l] * y[l];
            q[l] += x[l] * z[l];
        }
    }
    (
        (p[0] + p[1]) + (p[2] + p[3]) + tail_b,
        (q[0] + q[1]) + (q[2] + q[3]) + tail_c,
    )
}

/// Σ a_i b_i in four interleaved partial sums (equal lengths).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail = tail(ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Φ_Sᵀ (modes × |S|, row-major) of Φ_S (|S| × modes, row-major).
pub(super) fn modal_columns_transposed(phi: &[f64], modes: usize, phit: &mut [f64]) {
    let ns = phi.len() / modes.max(1);
    for (a, row) in phi.chunks_exact(modes.max(1)).enumerate() {
        for (j, &v) in row.iter().enumerate() {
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

impl ReducedSystem<'_> {
    /// f += T(t)ᵀ load(t) (if the tables have a load callback).
    fn add_load(&self, t: f64, at: GridPoint, f: &mut [f64]) {
        let md = self.model;
        if let Some(load) = &self.tables.load {
            let mut buf = self.buf.borrow_mut();
            load(t, &mut buf);
            for (a, &ra) in buf.iter().enumerate() {
                if ra != 0.0 {
                    for (i, fi) in f.iter_mut().enumerate().take(md.r) {
                        *fi += md.basis_value(at, a, i) * ra;
                    }
                }
            }
        }
    }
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
        let Some(tab) = &md.input else {
            // unit columns of B: column j of B̂ is row input_dofs[j] of T
            // (1 on P, Φ interpolated on S as `Table::value` does; the
            // zeros of the column add nothing)
            let np = md.phys.len();
            for (j, &uj) in self.u.iter().enumerate() {
                if uj == 0.0 {
                    continue;
                }
                let dof = md.input_dofs[j];
                if let Some(i) = md.phys.iter().position(|&p| p == dof) {
                    f[i] += uj;
                } else if let Ok(a) = md.modal.binary_search(&dof) {
                    for c in 0..md.modes {
                        f[np + c] += md.phi.value(at, a * md.modes + c) * uj;
                    }
                }
            }
            return self.add_load(t, at, f);
        };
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
        self.add_load(t, at, f);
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
