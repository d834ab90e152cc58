//! Modal analysis along the trajectory: modes at every grid time, tracked in
//! time, and their time derivatives.

// Dense numerics index several arrays by the same loop variable.
#![allow(clippy::needless_range_loop)]

use crate::engine::dense::{dot, Lu, PivotTol};

use super::{AmiTables, Matrix};

/// A tracked mode whose best MAC with its predecessor falls below this is
/// reported ([`TrackEventKind::LowMac`]).
pub const DEFAULT_MAC_THRESHOLD: f64 = 0.9;

/// The generalised symmetric eigensolver of the engine (one for engine,
/// perturbation and AMI).
pub use crate::engine::dense::symmetric_modes;

/// What a tracking diagnostic reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackEventKind {
    /// The eigenvalues of the two tracked modes changed order between
    /// t_{k−1} and t_k (a crossing, or a swap if the MACs are low).
    Crossing,
    /// The first mode's best match had a MAC below the threshold (veering or
    /// a grid too coarse to follow the mode); `modes.1` is the index of the
    /// new eigenpair (ascending order at `time`) it was matched to.
    LowMac,
}

/// A tracking diagnostic: at grid time `time` (the later of the two grid
/// points compared).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackEvent {
    pub time: f64,
    pub kind: TrackEventKind,
    /// Tracked mode indices (ordered by ω² at t0).
    pub modes: (usize, usize),
    /// The smaller tracking MAC of the modes involved, in [0, 1].
    pub mac: f64,
}

/// The modes of the modal partition S along the grid, tracked.
///
/// Mode j is the j-th lowest at t0 and is followed through time by MAC, so
/// `omega2` need not stay ascending after a crossing. Layout: `phi[k]` is
/// |S|×`width` row-major (row = DOF of S in `modal` order, column = mode;
/// `width` = |S| for the modal analysis, the basis columns only for an
/// [`ModalTrack::augmented`] track), stored consecutively for k = 0..nt.
#[derive(Clone, Debug, PartialEq)]
pub struct ModalTrack {
    /// Grid [s] (a single point if M0 and K0 are constant).
    pub t: Vec<f64>,
    /// The DOFs of S.
    pub modal: Vec<usize>,
    /// ω² [rad²/s²], nt × |S|, tracked order.
    pub omega2: Vec<f64>,
    /// Φ(t_k), mass-normalised w.r.t. M0,SS(t_k).
    pub phi: Vec<f64>,
    /// Φ̇(t_k) [1/s] and Φ̈(t_k) [1/s²]: see [`grid_derivatives`]. Empty in
    /// a modal analysis ([`ModalTrack::analyse`]: only the columns a basis
    /// uses are differentiated, by [`ModalTrack::leading`] or
    /// [`ModalTrack::augmented`]); see [`ModalTrack::has_derivatives`].
    pub phid: Vec<f64>,
    pub phidd: Vec<f64>,
    /// Crossings and low-MAC matches, in time order.
    pub events: Vec<TrackEvent>,
    /// Columns per grid point (|S|, or the basis of an augmented track).
    pub width: usize,
}

impl ModalTrack {
    /// Number of modal DOFs |S| (the rows of Φ).
    pub fn size(&self) -> usize {
        self.modal.len()
    }

    /// Φ(t_k) (clamped to the last grid point), |S|×`width` row-major.
    pub fn phi_at(&self, k: usize) -> &[f64] {
        slice(&self.phi, k, self.size() * self.width)
    }
    /// Whether Φ̇, Φ̈ are held (not by a modal analysis: see the field
    /// `phid`).
    pub fn has_derivatives(&self) -> bool {
        self.phid.len() == self.phi.len()
    }

    /// Φ̇(t_k), Φ̈(t_k) (clamped), |S|×`width`. Panics if the track holds
    /// none ([`ModalTrack::has_derivatives`]).
    pub fn phid_at(&self, k: usize) -> &[f64] {
        slice(&self.phid, k, self.size() * self.width)
    }
    pub fn phidd_at(&self, k: usize) -> &[f64] {
        slice(&self.phidd, k, self.size() * self.width)
    }
    /// ω²(t_k) of the tracked modes (`width` of them).
    pub fn omega2_at(&self, k: usize) -> &[f64] {
        slice(&self.omega2, k, self.width)
    }

    /// Modes of K0,SS, M0,SS at every grid time of `tables` (one point if M0
    /// and K0 are constant) on its modal set S, tracked by MAC with
    /// threshold `mac_threshold` for [`TrackEventKind::LowMac`].
    ///
    /// Tracking t_{k−1} → t_k: MAC_ij = (φ_iᵀ M ψ_j)² / ((φ_iᵀMφ_i)(ψ_jᵀMψ_j))
    /// with M = M0,SS(t_k), φ_i the tracked modes at t_{k−1}, ψ_j the new
    /// eigenvectors; pairs are assigned greedily by decreasing MAC; the sign
    /// of ψ_j is chosen so that φ_iᵀ M ψ_j > 0. Φ̇, Φ̈ are not formed (the
    /// field doc of `phid`: [`ModalTrack::leading`] and
    /// [`ModalTrack::augmented`] give them for a basis). Errors: the checks
    /// of [`AmiTables::check`], a non-positive-definite M0,SS (with time).
    pub fn analyse(tables: &AmiTables, mac_threshold: f64) -> Result<ModalTrack, String> {
        tables.check()?;
        let data = &*tables.data;
        let modal = &tables.modal[..];
        let n = data.n;
        let ns = modal.len();
        let constant = tables.is_constant(Matrix::Mass) && tables.is_constant(Matrix::Stiffness);
        let t: Vec<f64> = if constant {
            vec![data.t[0]]
        } else {
            data.t.clone()
        };
        let nt = t.len();
        let mut events = Vec::new();
        let mut mac = vec![0.0; ns * ns];
        let mut dots = vec![0.0; ns * ns];
        let mut pmp = vec![0.0; ns];
        // the rows and columns S of the n×n `full` into `out`
        let restrict = |full: &[f64], out: &mut [f64]| {
            for i in 0..ns {
                for j in 0..ns {
                    out[i * ns + j] = full[modal[i] * n + modal[j]];
                }
            }
        };
        // the eigenproblems of the grid points are independent: solved on
        // the available cores (the same bit for bit) into the tables, then
        // tracked in order in place (ω² and Φ of point k reordered and
        // signed once k − 1 is tracked)
        let (mut omega2, mut phi) = (vec![0.0; nt * ns], vec![0.0; nt * ns * ns]);
        crate::parallel::fill_chunks(
            nt,
            crate::parallel::default_threads(),
            [&mut omega2, &mut phi],
            [ns, ns * ns],
            || {
                let work = crate::engine::dense::EigenWorkspace::new();
                (
                    vec![0.0; ns * ns],
                    vec![0.0; ns * ns],
                    work,
                    vec![0.0; n * n],
                )
            },
            |(ks, ms, work, full), k, [lam, psi]| {
                restrict(tables.matrix_at(Matrix::Stiffness, k, full), ks);
                restrict(tables.mass_at(k), ms);
                crate::engine::dense::symmetric_modes_into(work, ks, ms, ns, lam, psi)
                    .map_err(|e| format!("AMI modal analysis at t = {} s: {e}", t[k]))
            },
            || "an AMI modal-analysis thread panicked".to_string(),
        )?;
        // the symmetric part ½(M + Mᵀ) of M0,SS(t_k), M ψ_j of the untracked
        // shapes ψ_j at t_k, the untracked ψ and λ of t_k, the tracked λ
        let (mut ms, mut mpsi, mut psi, mut lam) = (
            vec![0.0; ns * ns],
            vec![0.0; ns * ns],
            vec![0.0; ns * ns],
            vec![0.0; ns],
        );
        let mut lam_tracked = vec![0.0; ns];
        for k in 1..nt {
            // φ_iᵀ M ψ_j with the tracked φ_i of t_{k−1}: every sum runs
            // over its index in ascending order from −0 (`f64::sum`'s
            // start), the loops over the free index innermost
            restrict(tables.mass_at(k), &mut ms);
            psi.copy_from_slice(&phi[k * ns * ns..(k + 1) * ns * ns]);
            lam.copy_from_slice(&omega2[k * ns..(k + 1) * ns]);
            for i in 0..ns {
                let out = &mut mpsi[i * ns..(i + 1) * ns];
                out.fill(-0.0);
                for l in 0..ns {
                    let m_il = 0.5 * (ms[i * ns + l] + ms[l * ns + i]);
                    for (o, &p) in out.iter_mut().zip(&psi[l * ns..(l + 1) * ns]) {
                        *o += m_il * p;
                    }
                }
            }
            let (done, rest) = phi.split_at_mut(k * ns * ns);
            let prev = &done[(k - 1) * ns * ns..];
            dots.fill(-0.0);
            for i in 0..ns {
                let out = &mut dots[i * ns..(i + 1) * ns];
                for a in 0..ns {
                    let p_ai = prev[a * ns + i];
                    for (o, &m) in out.iter_mut().zip(&mpsi[a * ns..(a + 1) * ns]) {
                        *o += p_ai * m;
                    }
                }
            }
            // φ_iᵀ M φ_i = Σ_j (ψ_jᵀ M φ_i)² (the ψ_j are an M-orthonormal
            // basis); MAC_ij = (φ_iᵀ M ψ_j)² / φ_iᵀ M φ_i
            for i in 0..ns {
                let out = &dots[i * ns..(i + 1) * ns];
                pmp[i] = out.iter().map(|x| x * x).sum();
                for j in 0..ns {
                    let dij = out[j];
                    mac[i * ns + j] = dij * dij / pmp[i].max(f64::MIN_POSITIVE);
                }
            }
            let assign = greedy_assignment(&mac, ns);
            let cur = &mut rest[..ns * ns];
            for i in 0..ns {
                let j = assign[i];
                let sign = if dots[i * ns + j] < 0.0 { -1.0 } else { 1.0 };
                for a in 0..ns {
                    cur[a * ns + i] = sign * psi[a * ns + j];
                }
                lam_tracked[i] = lam[j];
                let m_ij = mac[i * ns + j];
                if m_ij < mac_threshold {
                    events.push(TrackEvent {
                        time: t[k],
                        kind: TrackEventKind::LowMac,
                        modes: (i, j),
                        mac: m_ij,
                    });
                }
            }
            let (om_done, om_rest) = omega2.split_at_mut(k * ns);
            let prev_l = &om_done[(k - 1) * ns..];
            for i in 0..ns {
                for j in i + 1..ns {
                    let before = prev_l[i] - prev_l[j];
                    let after = lam_tracked[i] - lam_tracked[j];
                    if before * after < 0.0 {
                        events.push(TrackEvent {
                            time: t[k],
                            kind: TrackEventKind::Crossing,
                            modes: (i, j),
                            mac: mac[i * ns + assign[i]].min(mac[j * ns + assign[j]]),
                        });
                    }
                }
            }
            om_rest[..ns].copy_from_slice(&lam_tracked);
        }
        Ok(ModalTrack {
            t,
            modal: modal.to_vec(),
            omega2,
            phi,
            phid: Vec::new(),
            phidd: Vec::new(),
            events,
            width: ns,
        })
    }

    /// The track of the first `modes` columns with their Φ̇, Φ̈
    /// ([`grid_derivatives`] of those columns: entry by entry, so the same
    /// bits as the columns of the derivatives of every mode). Allocates the
    /// three tables. Error if `modes` is not in 1..=`width`.
    pub fn leading(&self, modes: usize) -> Result<ModalTrack, String> {
        let (ns, w) = (self.size(), self.width);
        if modes == 0 || modes > w {
            return Err(format!(
                "AMI: modes = {modes} must be between 1 and the track's {w} columns"
            ));
        }
        let nt = self.t.len();
        let columns = |v: &[f64]| -> Vec<f64> {
            let mut out = Vec::with_capacity(nt * ns * modes);
            for row in v.chunks_exact(w) {
                out.extend_from_slice(&row[..modes]);
            }
            out
        };
        let phi = columns(&self.phi);
        let (phid, phidd) = if self.has_derivatives() {
            (columns(&self.phid), columns(&self.phidd))
        } else {
            grid_derivatives(&self.t, &phi, ns * modes)
        };
        Ok(ModalTrack {
            t: self.t.clone(),
            modal: self.modal.clone(),
            omega2: columns(&self.omega2),
            phi,
            phid,
            phidd,
            events: self.events.clone(),
            width: modes,
        })
    }
}

fn slice(v: &[f64], k: usize, len: usize) -> &[f64] {
    let k = k.min(v.len() / len - 1);
    &v[k * len..(k + 1) * len]
}

/// Assign row i to column `assign[i]` (a permutation) by repeatedly taking
/// the largest remaining entry of the n×n score matrix (ties: the lower
/// (row, column) pair first, order of `f64::total_cmp`).
///
/// When the rows' best columns (lowest column among equal scores) are
/// distinct, that is the assignment (each row's first pair in the order is
/// its best one, which no other row can take), found in O(n²); else the
/// pairs are sorted.
fn greedy_assignment(score: &[f64], n: usize) -> Vec<usize> {
    let mut assign = vec![usize::MAX; n];
    let mut taken = vec![false; n];
    let mut distinct = true;
    for i in 0..n {
        let row = &score[i * n..(i + 1) * n];
        let mut best = 0;
        for j in 1..n {
            if row[j].total_cmp(&row[best]).is_gt() {
                best = j;
            }
        }
        if n > 0 && taken[best] {
            distinct = false;
            break;
        }
        if n > 0 {
            assign[i] = best;
            taken[best] = true;
        }
    }
    if distinct {
        return assign;
    }
    greedy_assignment_sorted(score, n)
}

/// [`greedy_assignment`] by sorting all pairs (stable, decreasing score).
fn greedy_assignment_sorted(score: &[f64], n: usize) -> Vec<usize> {
    let mut pairs: Vec<(usize, usize)> = (0..n).flat_map(|i| (0..n).map(move |j| (i, j))).collect();
    pairs.sort_by(|a, b| score[b.0 * n + b.1].total_cmp(&score[a.0 * n + a.1]));
    let mut assign = vec![usize::MAX; n];
    let mut taken = vec![false; n];
    for (i, j) in pairs {
        if assign[i] == usize::MAX && !taken[j] {
            assign[i] = j;
            taken[j] = true;
        }
    }
    assign
}

/// First and second time derivatives of grid values `f` (nt blocks of `len`
/// values at times `t`, strictly increasing).
///
/// Contract: interior points use the three-point formulas of the quadratic
/// through t_{k−1}, t_k, t_{k+1} (second-order accurate for f' and, on a
/// uniform grid, f''; first order for f'' on a non-uniform one); the end
/// points use the quadratic through the first (last) three points, so f' is
/// second order there and f'' first order. nt = 2: the chord slope, f'' = 0;
/// nt = 1: both zero.
pub fn grid_derivatives(t: &[f64], f: &[f64], len: usize) -> (Vec<f64>, Vec<f64>) {
    let nt = t.len();
    let mut d1 = vec![0.0; f.len()];
    let mut d2 = vec![0.0; f.len()];
    if nt == 2 {
        let h = t[1] - t[0];
        for j in 0..len {
            let s = (f[len + j] - f[j]) / h;
            d1[j] = s;
            d1[len + j] = s;
        }
    }
    if nt < 3 {
        return (d1, d2);
    }
    for k in 0..nt {
        // stencil centre c, evaluate the quadratic at x = t[k]
        let c = k.clamp(1, nt - 2);
        let (t0, t1, t2) = (t[c - 1], t[c], t[c + 1]);
        let x = t[k];
        // Lagrange basis derivatives at x
        let l0 = ((x - t1) + (x - t2)) / ((t0 - t1) * (t0 - t2));
        let l1 = ((x - t0) + (x - t2)) / ((t1 - t0) * (t1 - t2));
        let l2 = ((x - t0) + (x - t1)) / ((t2 - t0) * (t2 - t1));
        let s0 = 2.0 / ((t0 - t1) * (t0 - t2));
        let s1 = 2.0 / ((t1 - t0) * (t1 - t2));
        let s2 = 2.0 / ((t2 - t0) * (t2 - t1));
        for j in 0..len {
            let (a, b, cc) = (f[(c - 1) * len + j], f[c * len + j], f[(c + 1) * len + j]);
            d1[k * len + j] = l0 * a + l1 * b + l2 * cc;
            d2[k * len + j] = s0 * a + s1 * b + s2 * cc;
        }
    }
    (d1, d2)
}

impl ModalTrack {
    /// The track of the basis "first `modes` modes + static-correction
    /// vectors" (modal truncation augmentation): at every grid time t_k,
    /// ψ_l = K_S,SS⁻¹ L_l(t_k) for the load shapes L_l (columns of the
    /// |S|×m row-major matrix that `load(k, ·)` writes, rows on S in `modal`
    /// order), M0,SS-orthonormalised against the kept modes and each other
    /// (modified Gram–Schmidt, two passes); with `depth` d > 1 followed by
    /// the blocks of the block Krylov sequence K_S,SS⁻¹ M0,SS ψ of the
    /// previous block (load-dependent Ritz vectors), each orthonormalised
    /// the same way, d·m candidates in block order of which the first
    /// min(d·m, |S| − modes) are used (d = 1: the static vectors only). A
    /// vector whose residual norm is below 1e-8 of its norm at some grid time
    /// (inside the span) is dropped at every time, so the basis size is the
    /// same along the grid. `self` must be a full modal analysis (`width` =
    /// |S|).
    ///
    /// Layout of the result (|S| rows, `width` = modes + extra columns):
    /// columns 0..modes the modes, then the kept vectors (the basis only:
    /// the remaining modes are not copied); ω² of an added vector is its
    /// Rayleigh quotient ψᵀK_Sψ. Φ̇, Φ̈ by
    /// [`grid_derivatives`] of the new columns (ψ(t) is as smooth as K0, M0
    /// and L: no sign ambiguity). Returns (track, extra). Errors: a singular
    /// K_S,SS (an exactly zero or non-finite pivot; with time), `modes` > |S|,
    /// `depth` = 0.
    ///
    /// Per grid point: one LU with partial pivoting of K_S,SS serves every
    /// solve (K_S is symmetric but need not be positive definite: the
    /// geometric stiffness can make it indefinite, ω² < 0 is a mode, so a
    /// Cholesky would refuse what is only indefinite); M0,SS b is formed
    /// once per basis vector b, when it enters the basis, and gives the
    /// inner products bᵀ M0,SS v = (M0,SS b)ᵀ v of Gram–Schmidt and the
    /// right-hand sides of the next Krylov block.
    pub fn augmented(
        &self,
        tables: &AmiTables,
        modes: usize,
        m: usize,
        depth: usize,
        load: &(dyn Fn(usize, &mut [f64]) + Sync),
    ) -> Result<(ModalTrack, usize), String> {
        let ns = self.size();
        let n = tables.data.n;
        if self.width != ns {
            return Err(format!(
                "AMI augmentation: the track has {} of {ns} columns (an augmented track; augment the modal analysis)",
                self.width
            ));
        }
        if modes > ns {
            return Err(format!("AMI augmentation: {modes} modes of {ns}"));
        }
        if depth == 0 {
            return Err("AMI augmentation: Krylov depth 0".into());
        }
        let m_load = m;
        let m = (depth * m).min(ns - modes);
        let nt = self.t.len();
        let modal = &self.modal;
        let nb = modes + m;
        let init = || AugmentWork {
            ks: vec![0.0; ns * ns],
            ms: vec![0.0; ns * ns],
            lu: Lu::new(ns),
            l: vec![0.0; ns * m_load],
            x: vec![0.0; ns * m_load],
            basis: vec![0.0; nb * ns],
            m_basis: vec![0.0; nb * ns],
            kv: vec![0.0; ns],
            full: vec![0.0; n * n],
        };
        // the grid points are independent: on the available cores, the
        // same bit for bit (per point: its ψ block, ns × m, which vectors it
        // kept and their Rayleigh quotients)
        type Point = (Vec<f64>, Vec<bool>, Vec<f64>);
        let per_point = crate::parallel::map_chunks(
            nt,
            crate::parallel::default_threads(),
            init,
            |w, k| -> Result<Point, String> {
                let mut psi_k = vec![0.0; ns * m];
                let mut keep = vec![true; m];
                let mut rq = vec![0.0; m];
                let kf = tables.matrix_at(Matrix::Stiffness, k, &mut w.full);
                let mf = tables.mass_at(k);
                for (i, &a) in modal.iter().enumerate() {
                    for (j, &b) in modal.iter().enumerate().skip(i) {
                        let k_ij = 0.5 * (kf[a * n + b] + kf[b * n + a]);
                        let m_ij = 0.5 * (mf[a * n + b] + mf[b * n + a]);
                        (w.ks[i * ns + j], w.ks[j * ns + i]) = (k_ij, k_ij);
                        (w.ms[i * ns + j], w.ms[j * ns + i]) = (m_ij, m_ij);
                    }
                }
                load(k, &mut w.l);
                w.lu.factor_with(&w.ks, PivotTol::Absolute(0.0))
                    .map_err(|_| {
                        format!(
                            "AMI static correction: K0 on the modal DOFs is singular at t = {} s",
                            self.t[k]
                        )
                    })?;
                // the kept modes and M0,SS times each (basis vector j at
                // basis[j·ns..], M0,SS times it at m_basis[j·ns..])
                let phi = self.phi_at(k);
                for j in 0..modes {
                    for a in 0..ns {
                        w.basis[j * ns + a] = phi[a * ns + j];
                    }
                    sym_times(
                        &w.ms,
                        &w.basis[j * ns..(j + 1) * ns],
                        &mut w.m_basis[j * ns..(j + 1) * ns],
                    );
                }
                // the current block of candidates, one after the other
                for c in 0..m {
                    let block = c % m_load;
                    if block == 0 {
                        // c = 0: K_S⁻¹ L; then the next Krylov block,
                        // K_S⁻¹ M_S (the previous block)
                        for b in 0..m_load.min(m - c) {
                            let x = &mut w.x[b * ns..(b + 1) * ns];
                            if c == 0 {
                                for a in 0..ns {
                                    x[a] = w.l[a * m_load + b];
                                }
                            } else {
                                let prev = modes + c - m_load + b;
                                x.copy_from_slice(&w.m_basis[prev * ns..(prev + 1) * ns]);
                            }
                            w.lu.solve(x);
                        }
                    }
                    let j = modes + c;
                    let (done, rest) = w.basis.split_at_mut(j * ns);
                    let v = &mut rest[..ns];
                    v.copy_from_slice(&w.x[block * ns..(block + 1) * ns]);
                    let (m_done, m_rest) = w.m_basis.split_at_mut(j * ns);
                    let mv = &mut m_rest[..ns];
                    sym_times(&w.ms, v, mv);
                    let norm0 = dot(v, mv).max(0.0).sqrt();
                    // modified Gram–Schmidt, two passes: bᵀ M v = (M b)ᵀ v
                    for _ in 0..2 {
                        for (b, mb) in done.chunks_exact(ns).zip(m_done.chunks_exact(ns)) {
                            let d = dot(mb, v);
                            for (x, &y) in v.iter_mut().zip(b) {
                                *x -= d * y;
                            }
                        }
                    }
                    sym_times(&w.ms, v, mv);
                    let norm = dot(v, mv).max(0.0).sqrt();
                    if norm.is_nan() || norm <= 1e-8 * norm0 {
                        keep[c] = false;
                        v.fill(0.0);
                        mv.fill(0.0);
                    } else {
                        for (x, y) in v.iter_mut().zip(mv.iter_mut()) {
                            *x /= norm;
                            *y /= norm;
                        }
                        sym_times(&w.ks, v, &mut w.kv);
                        rq[c] = dot(v, &w.kv);
                    }
                    for a in 0..ns {
                        psi_k[a * m + c] = v[a];
                    }
                }
                Ok((psi_k, keep, rq))
            },
            || "an AMI static-correction thread panicked".to_string(),
        )?;
        let mut keep = vec![true; m];
        for (_, keep_k, _) in &per_point {
            for (a, &b) in keep.iter_mut().zip(keep_k) {
                *a &= b;
            }
        }
        let kept: Vec<usize> = (0..m).filter(|&c| keep[c]).collect();
        let extra = kept.len();
        // the kept vectors (nt × ns × extra) and their ω²
        let width = modes + extra;
        let mut added = Vec::with_capacity(nt * ns * extra);
        let mut omega2 = Vec::with_capacity(nt * width);
        for (k, (psi_k, _, rq)) in per_point.iter().enumerate() {
            for a in 0..ns {
                added.extend(kept.iter().map(|&c| psi_k[a * m + c]));
            }
            omega2.extend_from_slice(&self.omega2_at(k)[..modes]);
            omega2.extend(kept.iter().map(|&c| rq[c]));
        }
        // columns 0..modes of Φ, then the added ones; Φ̇, Φ̈ of the basis
        // (formed entry by entry: the modes' columns are those of the
        // derivatives of every mode, bit for bit)
        let mut phi = Vec::with_capacity(nt * ns * width);
        for (row, src) in self.phi.chunks_exact(ns).enumerate() {
            phi.extend_from_slice(&src[..modes]);
            phi.extend_from_slice(&added[row * extra..(row + 1) * extra]);
        }
        drop(added);
        let (phid, phidd) = grid_derivatives(&self.t, &phi, ns * width);
        Ok((
            ModalTrack {
                t: self.t.clone(),
                modal: modal.clone(),
                omega2,
                phi,
                phid,
                phidd,
                events: self.events.clone(),
                width,
            },
            extra,
        ))
    }
}

/// The workspace of one chunk of grid points in [`ModalTrack::augmented`].
struct AugmentWork {
    /// The symmetric parts of K0,SS and M0,SS (|S|×|S|), the LU of K_S,SS.
    ks: Vec<f64>,
    ms: Vec<f64>,
    lu: Lu<f64>,
    /// The loads (|S|×m) and the current block of candidates (one after
    /// the other).
    l: Vec<f64>,
    x: Vec<f64>,
    /// The basis vectors, one after the other, and M0,SS times each.
    basis: Vec<f64>,
    m_basis: Vec<f64>,
    /// K_S,SS times a vector.
    kv: Vec<f64>,
    /// K0 of the grid point where it is formed ([`AmiTables::matrix_at`], n×n).
    full: Vec<f64>,
}

/// out = A v for the row-major symmetric |v|×|v| `a`, as Σ_l v_l (row l of
/// A) (= column l: contiguous, vectorisable).
fn sym_times(a: &[f64], v: &[f64], out: &mut [f64]) {
    let n = v.len();
    out.fill(0.0);
    for (&vl, row) in v.iter().zip(a.chunks_exact(n)) {
        for (o, &x) in out.iter_mut().zip(row) {
            *o += vl * x;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{greedy_assignment, greedy_assignment_sorted};

    #[test]
    fn greedy_assignment_equals_the_sorted_greedy_with_ties_and_conflicting_rows() {
        // a small linear congruential generator; scores quantised to few
        // levels so that ties and rows with the same best column are common
        let mut seed = 987654321u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut fast, mut conflicts) = (0, 0);
        for case in 0..3000 {
            let n = 1 + case % 7;
            let levels = [2.0, 5.0, 1e9][case % 3];
            let mut score: Vec<f64> = (0..n * n).map(|_| (next() * levels).floor()).collect();
            if case % 4 == 0 {
                // near-identity (tracking with small steps): the fast path
                for i in 0..n {
                    score[i * n + (i + case) % n] += 2.0 * levels;
                }
            }
            let sorted = greedy_assignment_sorted(&score, n);
            let mut seen = vec![false; n];
            for &j in &sorted {
                assert!(j < n && !seen[j], "case {case}: not a permutation");
                seen[j] = true;
            }
            assert_eq!(greedy_assignment(&score, n), sorted, "case {case}");
            // which branch the case took: the rows' best columns distinct?
            let best: Vec<usize> = (0..n)
                .map(|i| {
                    (0..n).fold(0, |b, j| {
                        if score[i * n + j] > score[i * n + b] {
                            j
                        } else {
                            b
                        }
                    })
                })
                .collect();
            let mut b = best.clone();
            b.sort();
            b.dedup();
            if b.len() == n {
                fast += 1;
            } else {
                conflicts += 1;
            }
        }
        assert!(fast > 500 && conflicts > 500, "{fast} {conflicts}");
    }
}
